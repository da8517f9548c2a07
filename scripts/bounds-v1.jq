# The `bounds` section of a muv-report/2 report.json in the flat layout of muv-report/1
# (docs/report.md): every field of the old layout, from the field it moved to.
#   jq -f scripts/bounds-v1.jq run/report.json       # or pipe `muv bounds` into it
(if has("schema") then .bounds else . end) as $b
| if $b == null then null else
{
  scenario: $b.scenario,
  omega: $b.omega,
  observer_p: $b.theorem1.p,
  observer_q: $b.theorem1.q,
  gamma: $b.theorem1.gamma.value,
  disturbance_rate_bound: $b.theorem1.disturbance_rate_bound,
  a0: $b.theorem1.a0,
  b0: $b.theorem1.b0,
  omega0: $b.theorem1.omega0,
  t_max_observer_s: $b.theorem1.t_max_s,
  t_max_observer_omega_s: $b.theorem1.t_max_omega_s,
  residual_v0: $b.theorem1.residual_v0,
  residual_observer_error: $b.theorem1.residual_error,
  delta_a_priori: $b.theorem1.delta_a_priori,
  controller_p: $b.theorem2.p,
  controller_q: $b.theorem2.q,
  j_bar: $b.theorem2.j_bar.value,
  gain_minima: [$b.gains.k10, $b.gains.k20, $b.gains.k11, $b.gains.k21, $b.gains.k12, $b.gains.k22],
  mass_max_eigenvalue: $b.gains.mass_max_eigenvalue,
  followers: $b.theorem2.followers,
  a1: $b.theorem2.a1,
  b1: $b.theorem2.b1,
  varsigma: $b.theorem2.varsigma.value,
  delta: $b.theorem2.delta.value,
  omega1_known_part: $b.theorem2.omega1_known_part,
  omega1: $b.theorem2.omega1,
  t_max_controller_s: $b.theorem2.t_max_s,
  t_max_controller_omega_s: $b.theorem2.t_max_omega_s,
  followers_without_bound: $b.theorem2.followers_without_bound,
  t_max_total_s: $b.t_max_total_s,
  t_max_total_omega_s: $b.t_max_total_omega_s,
  epsilon: $b.inter_event.epsilon.value,
  min_inter_event_bound_s: $b.inter_event.t_star_s,
  sample_period_s: $b.inter_event.sample_period_s,
  notes: ([$b.gains.note, $b.theorem1.gamma.note] + $b.theorem1.notes + [$b.theorem2.j_bar.note]
          + $b.theorem2.notes + [$b.theorem2.varsigma.note, $b.theorem2.delta.note, $b.inter_event.epsilon.note])
}
end
