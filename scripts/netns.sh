# Sourced by the scripts that need two "hosts" on one machine: `netns_up` makes network
# namespaces $A and $B joined by a veth pair ($VA in $A at $ADDR_A, $VB in $B at $ADDR_B);
# `netns_down` removes them. Root only.
tag=$$
A=muv-a-$tag B=muv-b-$tag VA=mva$tag VB=mvb$tag
ADDR_A=10.231.0.1 ADDR_B=10.231.0.2

netns_up() {
  ip netns add "$A" 2>/dev/null || return 1
  ip netns add "$B"
  ip link add "$VA" type veth peer name "$VB"
  ip link set "$VA" netns "$A"
  ip link set "$VB" netns "$B"
  ip -n "$A" addr add "$ADDR_A/24" dev "$VA"
  ip -n "$B" addr add "$ADDR_B/24" dev "$VB"
  for ns in "$A" "$B"; do ip -n "$ns" link set lo up; done
  ip -n "$A" link set "$VA" up
  ip -n "$B" link set "$VB" up
}

netns_down() {
  ip netns del "$A" 2>/dev/null || true
  ip netns del "$B" 2>/dev/null || true
}
