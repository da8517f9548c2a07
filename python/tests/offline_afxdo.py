#!/usr/bin/env python3
"""Offline check of the Python port of the paper's follower (examples/python/afxdo_et.py).

    python3 python/tests/offline_afxdo.py RUN_DIR [--follower 2]

RUN_DIR is a finished `muv sim … --csv all` run. Follower I's inputs are rebuilt sample by
sample as the Rust runtime hands them (src/replay.rs): its own η, ν from states.csv and, in the
scenario's edge order, each neighbour's η, alive flag and η̇ (a follower's J(η)ν, the leader's
analytic path derivative at t = k·dt). `AfxdoEt` runs on them, and every field it records is
compared bit for bit with follower-I.csv (χ_c, not in the CSV, with follower-I.bin when present).
Restarts (report.json's faults) start a new controller at their sample; other gaps in
follower-I.csv are missed samples, which the controller resumes from. Exit 0 when every field of
every sample has the same bits, 1 when one differs, 2 when the run cannot be checked.

Only the standard library: the run's CSV numbers are shortest round-trip text, so float() gives
their exact bits.
"""

import argparse
import csv
import importlib.util
import json
import math
import struct
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "python" / "afxdo_et.py"

# follower-I.csv's columns after t, as (field, width); then event, seq.
VECTOR_FIELDS = [
    ("eta_tilde", 6),
    ("nu_tilde", 6),
    ("f_hat", 6),
    ("gamma_hat", 1),
    ("tau_bar", 6),
    ("tau", 6),
    ("thrust", 8),
]


def load_example():
    spec = importlib.util.spec_from_file_location("afxdo_et", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def round_half_away(x):
    """Rust's f64::round (half away from zero), for x ≥ 0."""
    f = math.floor(x)
    return int(f) + (1 if x - f >= 0.5 else 0)


def bits(x):
    return struct.pack("<d", x)


def same(a, b):
    """Bit equality, a NaN equal to any NaN (the CSV prints every NaN the same)."""
    return bits(a) == bits(b) or (math.isnan(a) and math.isnan(b))


# -- the leader's path, as src/paper/trajectory.rs -------------------------------------------


def leader_at(leader, t):
    """η₀(t), η̇₀(t) of the `[leader]` table."""
    eta0 = [float(x) for x in leader["eta0"]]
    if leader["trajectory"] == "helix":
        r, w, climb = float(leader["radius"]), float(leader["angular_rate"]), float(leader["climb_rate"])
        s, c = math.sin(w * t), math.cos(w * t)
        p = [r * s, r * c - r, climb * t, 0.0, 0.0, -w * t]
        v = [r * w * c, -r * w * s, climb, 0.0, 0.0, -w]
    elif leader["trajectory"] == "dubins":
        shape = [float(leader[k]) for k in ("segment_s", "speed", "turn_radius", "climb_rate")]
        p, v = dubins(t, *shape)
    else:
        raise SystemExit(f"unknown leader trajectory {leader['trajectory']!r}")
    return [a + b for a, b in zip(eta0, p)], v


def dubins(t, seg, v, r, climb):
    w = math.pi / seg
    leg = v * seg
    index = 0 if t < seg else min(math.floor(t / seg), 5)
    tau = t - float(index) * seg
    depth = climb * t if index == 0 else climb * seg
    dz = climb if index == 0 else 0.0
    s, c = math.sin(w * tau), math.cos(w * tau)
    x, y, psi, dx, dy, dpsi = {
        0: lambda: (v * t, 0.0, 0.0, v, 0.0, 0.0),
        1: lambda: (v * tau + leg, 0.0, 0.0, v, 0.0, 0.0),
        2: lambda: (r * s + 2.0 * leg, r - r * c, w * tau, r * w * c, r * w * s, w),
        3: lambda: (-v * tau + 2.0 * leg, 2.0 * r, math.pi, -v, 0.0, 0.0),
        4: lambda: (-r * s + leg, 3.0 * r - r * c, math.pi - w * tau, -r * w * c, r * w * s, -w),
        5: lambda: (v * tau + leg, 4.0 * r, 0.0, v, 0.0, 0.0),
    }[index]()
    return [x, y, depth, 0.0, 0.0, psi], [dx, dy, dz, 0.0, 0.0, dpsi]


# -- the recordings (bincode, standard config: varint integers, f64 little endian) -----------


def read_bin(path, layout):
    """The records of a muv recording: `layout` is a list of 'u' (varint), 'b' (bool) and n
    (n f64s). Returns a list of records, each a list of values (f64 groups as lists)."""
    data = path.read_bytes()
    if data[:8] != b"MUVREC1\0":
        return None
    end = 16 + struct.unpack_from("<Q", data, 8)[0]
    pos, out = 16, []
    while pos < end:
        rec = []
        for item in layout:
            if item == "u":
                b = data[pos]
                size = {251: 2, 252: 4, 253: 8}.get(b, 0)
                rec.append(b if size == 0 else int.from_bytes(data[pos + 1 : pos + 1 + size], "little"))
                pos += 1 + size
            elif item == "b":
                rec.append(bool(data[pos]))
                pos += 1
            else:
                rec.append(list(struct.unpack_from(f"<{item}d", data, pos)))
                pos += 8 * item
        out.append(rec)
    return out


# -- the run ----------------------------------------------------------------------------------


def read_states(path, dt):
    """states.csv, grouped by sample: {step: {id: state}}, in step order."""
    by_step = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            t = float(row["t"])
            step = round_half_away(t / dt)
            if not same(float(step) * dt, t):
                raise SystemExit(f"states.csv: t = {t} is not k·dt")
            state = SimpleNamespace(
                step=step,
                t=t,
                id=int(row["vehicle"]),
                alive=row["alive"] == "1",
                eta=[float(row[k]) for k in ("x", "y", "z", "phi", "theta", "psi")],
                nu=[float(row[k]) for k in ("u", "v", "w", "p", "q", "r")],
            )
            by_step.setdefault(step, {})[state.id] = state
    return by_step


def read_follower_csv(path, dt):
    rows = {}
    with open(path, newline="") as f:
        reader = csv.reader(f)
        next(reader)
        for row in reader:
            t = float(row[0])
            vals, k = {}, 1
            for name, width in VECTOR_FIELDS:
                v = [float(x) for x in row[k : k + width]]
                vals[name] = v[0] if width == 1 else v
                k += width
            vals["event"] = row[k] == "1"
            vals["seq"] = int(row[k + 1])
            rows[round_half_away(t / dt)] = vals
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--follower", type=int, default=2)
    ap.add_argument("--controller", help="the run's --controller (default: report.json's)")
    args = ap.parse_args()
    run = args.run_dir
    fid = args.follower

    scenario_path = run / "scenario.toml"
    scenario = tomllib.loads(scenario_path.read_text())
    # As Scenario::load: the vehicle file is relative to the scenario file's directory.
    vehicle = tomllib.loads((scenario_path.parent / scenario["scenario"]["vehicle"]).read_text())
    report = json.loads((run / "report.json").read_text()) if (run / "report.json").exists() else {}
    controller = args.controller or report.get("controller")
    if controller is None:
        raise SystemExit("no report.json: say --controller")
    for table in ("links", "broadcast", "receiver"):
        if table in scenario:  # written into scenario.toml only when not the ideal default
            print(f"{run}: [{table}] is not ideal: delivered neighbour states are not rebuilt here", file=sys.stderr)
            return 2
    dt = float(scenario["scenario"]["dt"])
    steps = round_half_away(float(scenario["scenario"]["duration"]) / dt)
    specs = [f for f in scenario["follower"] if f["id"] == fid]
    if not specs:
        print(f"{run}: no follower {fid}", file=sys.stderr)
        return 2
    spec = specs[0]
    # The muv_follower context: what the package hands setup().
    ctx = SimpleNamespace(
        id=fid,
        dt=dt,
        steps=steps,
        controller=controller,
        scenario=scenario,
        vehicle=vehicle,
        spec=spec,
        edges=list(spec["neighbours"]),
    )
    faults = report.get("faults", [])
    restarts = {round_half_away(f["at_s"] / dt) for f in faults if f["kind"] == "restart" and f["follower"] == fid}

    afx = load_example()
    states = read_states(run / "states.csv", dt)
    recorded = read_follower_csv(run / f"follower-{fid}.csv", dt)
    # χ_c is in the recording only; η̇ of every vehicle too, to check the rebuilt inputs.
    fbin = run / f"follower-{fid}.bin"
    chi_c = {}
    if fbin.exists():
        for r in read_bin(fbin, ["u", 6, 6, 6, 1, 6, 6, 6, 8, "b", "u"]) or []:
            chi_c[r[0]] = r[5]
    sbin = run / "states.bin"
    eta_dot_rec = {}
    if sbin.exists():
        for r in read_bin(sbin, ["u", "u", "b", 6, 6, 6, 6]) or []:
            eta_dot_rec[(r[0], r[1])] = r[5]

    fields = [name for name, _ in VECTOR_FIELDS] + (["chi_c"] if chi_c else []) + ["event", "seq"]
    stats = {f: [0.0, 0.0] for f in fields}  # max |Δ|, max |Δ|/|rust|
    first = None
    input_mismatch = None
    events = [0, 0]
    n = 0
    ctrl = None
    for step in sorted(states):
        sample = states[step]
        if step not in recorded:
            continue  # not run: dead, or a missed sample
        t = float(step) * dt
        eta0, eta0_dot = leader_at(scenario["leader"], t)
        if input_mismatch is None and 0 in sample and not all(map(same, eta0, sample[0].eta)):
            input_mismatch = f"sample {step}: the leader's η of the path {eta0} is not states.csv's {sample[0].eta}"
        neighbours = []
        for edge in spec["neighbours"]:
            j = sample[edge["id"]]
            eta_dot = eta0_dot if j.id == 0 else afx.pose_rate(j.eta, j.nu)
            rec = eta_dot_rec.get((step, j.id))
            if input_mismatch is None and rec is not None and not all(map(same, eta_dot, rec)):
                input_mismatch = f"sample {step}: η̇ of vehicle {j.id} rebuilt as {eta_dot}, states.bin has {rec}"
            neighbours.append(SimpleNamespace(id=j.id, eta=tuple(j.eta), eta_dot=tuple(eta_dot), alive=j.alive))
        me = sample[fid]
        own = SimpleNamespace(
            step=step,
            t=t,
            id=fid,
            alive=me.alive,
            eta=tuple(me.eta),
            nu=tuple(me.nu),
            eta_dot=tuple(afx.pose_rate(me.eta, me.nu)),
        )
        if ctrl is None or step in restarts:
            ctrl = afx.AfxdoEt()
            ctrl.setup(ctx)
        leader = next((x for x in neighbours if x.id == 0), None)
        command = ctrl.step(t, own, neighbours, leader)
        py = ctrl.record()
        if (command is None) == py["event"]:
            raise SystemExit(f"sample {step}: step() returned {command!r} but record() says event = {py['event']}")
        rust = dict(recorded[step])
        if chi_c:
            rust["chi_c"] = chi_c.get(step)
        n += 1
        events[0] += rust["event"]
        events[1] += py["event"]
        for f in fields:
            a, b = rust[f], py[f]
            if f in ("event", "seq"):
                diff = [] if a == b else [(None, float(a), float(b))]
            else:
                a, b = (a, b) if isinstance(a, list) else ([a], [b])
                diff = [(i, x, y) for i, (x, y) in enumerate(zip(a, b)) if not same(x, y)]
            for i, x, y in diff:
                d = abs(y - x)
                stats[f][0] = max(stats[f][0], d)
                stats[f][1] = max(stats[f][1], d / abs(x) if x != 0.0 else math.inf)
                if first is None:
                    first = (step, f if i is None else f"{f}[{i}]", x, y)

    if input_mismatch:
        print(f"inputs: {input_mismatch}")
    if n == 0:
        print(f"{run}: follower {fid} ran no sample", file=sys.stderr)
        return 2
    if first is None:
        print(f"identical: {n} samples ({controller}, follower {fid}, fields {', '.join(fields)})")
        return 0
    step, f, x, y = first
    print(f"first difference: sample {step} (t = {step * dt:g} s), {f}: rust {x!r}, python {y!r}, difference {y - x!r}")
    print(f"{n} samples compared; events rust {events[0]}, python {events[1]}")
    print(f"{'field':<10} {'max |Δ|':>12} {'max |Δ|/|rust|':>15}")
    for f in fields:
        print(f"{f:<10} {stats[f][0]:>12.3e} {stats[f][1]:>15.3e}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
