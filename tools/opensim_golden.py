#!/usr/bin/env python3
"""Reference trajectories of the eye plant from OpenSim 4.6.

Runs excitation files (CSV: a header of muscle names, one row per 10 ms control
step, values held constant over the step) through OpenSim with a
PrescribedController (one Constant per muscle, updated each step), a fresh
Manager per step (RungeKuttaMerson, accuracy 1e-8), and writes CSVs in the
format of `ocular simulate`. Outputs are read from a state whose variables were
set with setY, and each PoG marker is checked against the coordinates.

    pip install opensim==4.6
    python3 tools/opensim_golden.py --suite crates/ocular-sim/tests/golden
    python3 tools/opensim_golden.py --excitations IN.csv --out OUT.csv
    python3 tools/opensim_golden.py --write-v4   # models/EyeSkullModel_1_v4.osim
    python3 tools/opensim_golden.py --compliant-suite crates/ocular-sim/tests/golden/compliant
    python3 tools/opensim_golden.py --family crates/ocular-sim/tests/golden/family --accuracy 1e-10 [--shard K/N]
    python3 tools/opensim_golden.py --model models/upat/UPAT_Eye_Model_Passive_Pulleys_v4.osim --model-family crates/ocular-sim/tests/golden/upat --accuracy 1e-10
    python3 tools/opensim_golden.py --statics crates/ocular-control/tests/golden --ocular target/release/ocular
    python3 tools/opensim_golden.py --variants crates/ocular-sim/tests/golden/variants --accuracy 1e-10 --ocular target/release/ocular

The family is 48 sequences of 100-300 steps drawn from their names
(FAMILY_KINDS x FAMILY_SEEDS: ou_00 ... mix_07; the name seeds the generator):
Ornstein-Uhlenbeck noise, pulse-step bursts on random muscle subsets, on/off
rails, slow antagonist sweeps, co-contraction with noise, and mixes. Its
references hold only the compared columns, gzipped; --shard K/N runs every
N-th member from the K-th, so N processes can share the work.

The compliant suite runs variants of the paper's model with elastic tendons
(the paper's model has rigid ones): every muscle gets
ignore_tendon_compliance = false and a skeletal-muscle v_max of 10 l_opt/s
(the paper's 1000 would make the fibre-length ODE too stiff to integrate in a
test); "damped" uses OpenSim's default fibre damping 0.1, "undamped" the
classic Hill model (damping 0, which needs minimum_activation and min_control
of at least 0.01). Each variant goes to its own directory, its model file as
model.osim beside the sequences (`ocular validate --golden DIR` uses it), with
equilibrium.csv: the fibre lengths Model.equilibrateMuscles gives at the
default state and at one posed, activated state.
"""
import argparse
import csv
import math
import os
import random
import sys

import opensim as osim

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DEFAULT_MODEL = os.path.join(ROOT, "models", "EyeSkullModel_1.osim")
MUSCLES = ["rLR", "rMR", "rSR", "rIR", "rSO", "rIO", "lLR", "lMR", "lSR", "lIR", "lSO", "lIO"]
DT = 0.01


# Muscles per family row: 12 for the paper's model; --model-family sets it
# from the model (the generators draw per muscle, so 12 keeps the paper's
# family as it was drawn).
NM = 12


def model_muscles(path):
    """The muscle names of a model, in file order."""
    m = osim.Model(path)
    ms = m.getMuscles()
    return [ms.get(i).getName() for i in range(ms.getSize())]


def loadable_copy(path, out_dir):
    """A copy of the model OpenSim 4.6 can load: its ControllerSet emptied
    (a plugin controller such as the UPAT model's FixationController makes
    OpenSim throw; ocular ignores controllers, its excitations replace them)."""
    import re

    with open(path) as f:
        text = f.read()
    text, n = re.subn(r"(<ControllerSet>\s*<objects>).*?(</objects>)", r"\1\2", text, flags=re.S)
    # Files of the 4.0 beta format (Version 30516, the UPAT model's) name
    # bodies by paths relative to a model without sets ("../r_eye"), which
    # OpenSim 4.6 does not update: point them at /bodyset and /ground.
    bodies = set(re.findall(r'<Body name="([^"]+)"', text))

    def absolute(m):
        short = m.group(2).strip().rsplit("/", 1)[-1]
        if short in bodies:
            return f"<{m.group(1)}>/bodyset/{short}</{m.group(1)}>"
        if short == "ground":
            return f"<{m.group(1)}>/ground</{m.group(1)}>"
        return m.group(0)

    text = re.sub(r"<(socket_\w+)>([^<]*)</\1>", absolute, text)
    dst = os.path.join(out_dir, "opensim_model.osim")
    with open(dst, "w") as f:
        f.write(text)
    return dst


def rot_xyz(a, b, c):
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    rx = [[1, 0, 0], [0, ca, -sa], [0, sa, ca]]
    ry = [[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]]
    rz = [[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]]
    mul = lambda p, q: [[sum(p[i][k] * q[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    return mul(mul(rx, ry), rz)


def simulate(model_path, rows, names, accuracy=1e-8):
    model = osim.Model(model_path)
    ctrl = osim.PrescribedController()
    muscles = model.getMuscles()
    for n in names:
        ctrl.addActuator(muscles.get(n))
        ctrl.prescribeControlForActuator(n, osim.Constant(0.0))
    model.addController(ctrl)
    state = model.initSystem()
    funcs = [osim.Constant.safeDownCast(ctrl.get_ControlFunctions().get(i)) for i in range(len(names))]
    coords = [model.getCoordinateSet().get(i) for i in range(model.getCoordinateSet().getSize())]
    coords = [c for c in coords if not c.getDefaultLocked()]
    markers = [model.getMarkerSet().get(i) for i in range(model.getMarkerSet().getSize())]
    mus = [muscles.get(i) for i in range(muscles.getSize())]
    header = ["time"]
    header += [c.getName() for c in coords] + [c.getName() + ".speed" for c in coords]
    for m in mus:
        header += [m.getName() + s for s in (".activation", ".length", ".fiber_length", ".tendon_force")]
    for mk in markers:
        header += [mk.getName() + s for s in (".x", ".y", ".z")]

    report = osim.State(state)

    def record(st, t):
        report.setTime(t)
        report.setY(st.getY())
        model.realizeReport(report)
        row = [t]
        row += [c.getValue(report) for c in coords] + [c.getSpeedValue(report) for c in coords]
        for m in mus:
            row += [m.getActivation(report), m.getLength(report), m.getFiberLength(report), m.getTendonForce(report)]
        for mk in markers:
            p = mk.getLocationInGround(report)
            row += [p.get(0), p.get(1), p.get(2)]
        # PoG markers must equal centre + R_xyz(q)·(1,0,0) (cache staleness check;
        # the paper's model).
        paper = model.getMarkerSet().contains("RPOG")
        for eye in ("r", "l") if paper else ():
            q = [model.getCoordinateSet().get(eye + n).getValue(report)
                 for n in ("in_ex_cyclotorsion", "ab_ad_duction", "infra_supra_duction")]
            R = rot_xyz(*q)
            c = model.getMarkerSet().get(eye.upper() + "Eye").getLocationInGround(report)
            pog = model.getMarkerSet().get(eye.upper() + "POG").getLocationInGround(report)
            err = max(abs(c.get(i) + R[i][0] - pog.get(i)) for i in range(3))
            if err > 1e-9:
                sys.exit(f"stale marker at t={t}: {err}")
        return row

    out = [record(state, 0.0)]
    t = 0.0
    for r in rows:
        for f, v in zip(funcs, r):
            f.setValue(v)
        state.setY(osim.Vector(state.getY()))  # invalidates cached controls
        mgr = osim.Manager(model)
        mgr.setIntegratorAccuracy(accuracy)
        state.setTime(t)
        mgr.initialize(state)
        model.realizeVelocity(state)
        got = [muscles.get(n).getExcitation(state) for n in names]
        if max(abs(a - b) for a, b in zip(got, r)) > 1e-12:
            sys.exit(f"controls not applied at t={t}: {got} vs {r}")
        state = osim.State(mgr.integrate(t + DT))  # copy: the manager owns its state
        t = round(t + DT, 10)
        out.append(record(state, t))
    return header, out


COMPLIANT_VARIANTS = {
    "damped": {"fiber_damping": "0.1"},
    "undamped": {"fiber_damping": "0", "minimum_activation": "0.01", "min_control": "0.01"},
}


def compliant_variant(text, kind):
    """The paper's model text with elastic tendons (see the module doc)."""
    import re

    props = {"ignore_tendon_compliance": "false", "max_contraction_velocity": "10"}
    props.update(COMPLIANT_VARIANTS[kind])
    for tag, value in props.items():
        text, n = re.subn(rf"<{tag}>[^<]*</{tag}>", f"<{tag}>{value}</{tag}>", text)
        if n != 12:
            sys.exit(f"expected 12 <{tag}> elements, found {n}")
    return text


def compliant_suite():
    """Short sequences for the compliant variants (excitations >= 0.01)."""
    full = suite()
    seqs = {
        "pulse_step": full["pulse_step"][:30],
        "random_iid": [[max(0.01, v) for v in r] for r in full["random_iid"][:20]],
        "pair_vertical": full["pair_vertical"][:30],
    }
    return seqs


EQUILIBRIUM_POSES = {
    # case: (coordinate values, rad; activation of muscle i)
    "default": ({}, None),
    "posed": ({"rab_ad_duction": 0.3, "rinfra_supra_duction": -0.2, "lab_ad_duction": -0.25,
               "lin_ex_cyclotorsion": 0.1}, lambda i: 0.3 + 0.05 * i),
}


def equilibrium(model_path):
    """Fibre lengths after Model.equilibrateMuscles (as osim-rl's reset calls it)."""
    model = osim.Model(model_path)
    rows = []
    for case, (coords, act) in EQUILIBRIUM_POSES.items():
        state = model.initSystem()
        for name, v in coords.items():
            model.getCoordinateSet().get(name).setValue(state, v)
        mus = model.getMuscles()
        if act is not None:
            for i in range(mus.getSize()):
                mus.get(i).setActivation(state, act(i))
        model.equilibrateMuscles(state)
        model.realizeDynamics(state)
        for i in range(mus.getSize()):
            m = mus.get(i)
            rows.append([case, m.getName(), m.getActivation(state), m.getLength(state),
                         m.getFiberLength(state), m.getTendonForce(state)])
    return rows


STATICS_TARGETS = [(0.0, 0.0), (0.1, -0.1), (-0.16, 0.32), (0.16, -0.32)]


def posed_model(text, pose_deg, activations):
    """The model text with each coordinate's default value at `pose_deg` and
    each muscle's default activation at `activations` (name -> value)."""
    import re

    for name, deg in pose_deg.items():
        pat = rf'(<Coordinate name="{name}">.*?<default_value>)[^<]*(</default_value>)'
        text, n = re.subn(pat, lambda m: f"{m.group(1)}{math.radians(deg)!r}{m.group(2)}", text, flags=re.S)
        if n != 1:
            sys.exit(f"coordinate {name}: {n} default values")
    for name, a in activations.items():
        pat = rf'(<Millard2012EquilibriumMuscle name="{name}">.*?<default_activation>)[^<]*(</default_activation>)'
        text, n = re.subn(pat, lambda m: f"{m.group(1)}{a!r}{m.group(2)}", text, flags=re.S)
        if n != 1:
            sys.exit(f"muscle {name}: {n} default activations")
    return text


def statics_cases(model_path, out_dir, ocular_bin, accuracy):
    """For each of STATICS_TARGETS: ocular's static optimisation (`ocular statics
    --json`), and OpenSim started at that pose at rest with those activations
    and the same excitations held for 1 s."""
    import json
    import subprocess
    import tempfile

    os.makedirs(out_dir, exist_ok=True)
    with open(model_path) as f:
        text = f.read()
    for dy, dz in STATICS_TARGETS:
        name = f"statics_{dy:+.2f}_{dz:+.2f}"
        js = subprocess.run([ocular_bin, "statics", "--target", f"{dy},{dz}", "--json"],
                            check=True, capture_output=True, text=True).stdout
        st = json.loads(js)
        act = {m["name"]: m["activation"] for m in st["muscles"]}
        with tempfile.NamedTemporaryFile("w", suffix=".osim", delete=False) as f:
            f.write(posed_model(text, st["pose_deg"], act))
            posed = f.name
        try:
            rows = [[act[n] for n in MUSCLES]] * 100
            header, out = simulate(posed, rows, MUSCLES, accuracy)
        finally:
            os.unlink(posed)
        keep = [i for i, h in enumerate(header) if h == "time" or "Eye." in h or "POG." in h
                or (h in st["pose_deg"])]
        with open(os.path.join(out_dir, f"{name}.json"), "w") as f:
            json.dump({"dy": dy, "dz": dz, **st}, f, indent=1)
        write_csv(os.path.join(out_dir, f"{name}.opensim.csv"), [header[i] for i in keep],
                  [[r[i] for i in keep] for r in out])
        print(name, flush=True)


# Clinical variants (ocular model --variant): each set is a directory with
# its variants.txt; OpenSim runs the file `ocular model --write` makes.
VARIANT_SETS = {
    "weaken": ["weaken:rLR:0.5", "weaken:lSO:0.3", "weaken:rIR:2"],
    "resect": ["resect:rMR:5", "resect:lLR:4", "resect:rSR:2"],
    "recess": ["recess:rMR:5", "recess:lLR:6", "recess:rIO:4", "recess:lSO:3"],
    "palsy": ["cn3:right", "cn6:left"],
    "cn6_surgery": ["cn6:right", "recess:rMR:5", "resect:rLR:5"],
}
VARIANT_SEQUENCES = ("pulse_step", "pair_horizontal_conjugate", "pair_vertical", "pair_oblique",
                     "random_walk", "bang_bang", "ou_00", "mix_01")


def variant_cases(out_root, ocular_bin, accuracy, only):
    """Each VARIANT_SETS entry through `ocular model --write` and OpenSim. A
    palsied muscle (max_control <= minimum_activation) is given 0 in OpenSim,
    whose forward simulation does not clamp controls; the excitation files
    keep the sequence's own values, which ocular's plant ignores."""
    import subprocess
    import tempfile

    full = suite()
    for name, specs in VARIANT_SETS.items():
        if only and name not in only:
            continue
        d = os.path.join(out_root, name)
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, "variants.txt"), "w") as f:
            f.write("\n".join(specs) + "\n")
        with tempfile.NamedTemporaryFile("w", suffix=".osim", delete=False) as f:
            edited = f.name
        try:
            cmd = [ocular_bin, "model", "--write", edited]
            for s in specs:
                cmd += ["--variant", s]
            subprocess.run(cmd, check=True, capture_output=True)
            m = osim.Model(edited)
            palsied = set()
            for i in range(m.getMuscles().getSize()):
                mu = osim.Millard2012EquilibriumMuscle.safeDownCast(m.getMuscles().get(i))
                if mu.get_max_control() <= mu.get_minimum_activation():
                    palsied.add(mu.getName())
            for seq in VARIANT_SEQUENCES:
                rows = full[seq] if seq in full else family_sequence(seq)
                write_csv(os.path.join(d, f"{seq}.excitations.csv"), MUSCLES, rows)
                fed = [[0.0 if MUSCLES[i] in palsied else v for i, v in enumerate(r)] for r in rows]
                header, out = simulate(edited, fed, MUSCLES, accuracy)
                keep = compared_columns(header)
                write_gz_csv(os.path.join(d, f"{seq}.opensim.csv.gz"), [header[i] for i in keep],
                             [[r[i] for i in keep] for r in out])
                print(name, seq, len(rows), "steps", flush=True)
        finally:
            os.unlink(edited)


def read_excitations(path):
    with open(path) as f:
        rd = csv.reader(f)
        names = next(rd)
        rows = [[float(v) for v in r] for r in rd if r]
    return names, rows


def write_csv(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.12g}" for v in r])


def suite():
    """Excitation sequences: name -> rows (12 values per 10 ms step)."""
    base = 0.05
    seqs = {}
    for i, m in enumerate(MUSCLES):
        rows = []
        for k in range(40):
            r = [base] * 12
            r[i] = 1.0 if k < 25 else base
            rows.append(r)
        seqs[f"single_{m}"] = rows
    idx = {m: i for i, m in enumerate(MUSCLES)}

    def pair(a, b, n=60, period=20):
        rows = []
        for k in range(n):
            r = [base] * 12
            hi = a if (k // period) % 2 == 0 else b
            for m in hi:
                r[idx[m]] = 0.8
            rows.append(r)
        return rows

    seqs["pair_horizontal_conjugate"] = pair(["rLR", "lMR"], ["rMR", "lLR"])
    seqs["pair_vertical"] = pair(["rSR", "lSR", "rIO", "lIO"], ["rIR", "lIR", "rSO", "lSO"])
    seqs["pair_oblique"] = pair(["rSO", "lSO"], ["rIO", "lIO"])
    seqs["all_half"] = [[0.5] * 12 for _ in range(40)]
    seqs["all_zero"] = [[0.0] * 12 for _ in range(40)]
    seqs["all_one"] = [[1.0] * 12 for _ in range(40)]
    rng = random.Random(20221)
    seqs["random_iid"] = [[rng.random() for _ in range(12)] for _ in range(50)]
    walk = [0.2] * 12
    rows = []
    for _ in range(60):
        walk = [min(1.0, max(0.0, w + rng.gauss(0, 0.15))) for w in walk]
        rows.append(list(walk))
    seqs["random_walk"] = rows
    bang = []
    for k in range(60):
        on = (k // 6) % 2 == 0
        r = []
        for i in range(12):
            r.append(1.0 if (on ^ (i % 2 == 1)) else 0.0)
        bang.append(r)
    seqs["bang_bang"] = bang
    # Pulse-step saccade: rightward, both eyes.
    ps = []
    for k in range(60):
        r = [base] * 12
        if k < 4:
            r[idx["rLR"]] = r[idx["lMR"]] = 1.0
            r[idx["rMR"]] = r[idx["lLR"]] = 0.0
        else:
            r[idx["rLR"]] = r[idx["lMR"]] = 0.3
            r[idx["rMR"]] = r[idx["lLR"]] = 0.02
        ps.append(r)
    seqs["pulse_step"] = ps
    return seqs


# The generated family: (name, seed) pairs. Each name's prefix picks the
# generator; the seed alone decides the sequence, so anyone can regenerate it.
FAMILY_KINDS = ("ou", "burst", "rail", "sweep", "cocontract", "mix")
FAMILY_SEEDS = 8  # sequences per kind


def family_names():
    return [f"{kind}_{s:02d}" for kind in FAMILY_KINDS for s in range(FAMILY_SEEDS)]


def _clip(v, lo=0.0, hi=1.0):
    return min(hi, max(lo, v))


def _ou(rng, n, tau, mean, sd):
    """Ornstein-Uhlenbeck noise per muscle sampled every 10 ms, exact discretisation."""
    phi = math.exp(-DT / tau)
    x = [mean + sd * rng.gauss(0, 1) for _ in range(NM)]
    rows = []
    for _ in range(n):
        x = [mean + phi * (v - mean) + sd * math.sqrt(1 - phi * phi) * rng.gauss(0, 1) for v in x]
        rows.append([_clip(v) for v in x])
    return rows


def _bursts(rng, n, base):
    """Pulse-step bursts on random muscle subsets at random times."""
    rows = []
    level = [base] * NM
    k = 0
    while k < n:
        hold = rng.randint(5, 30)
        subset = rng.sample(range(NM), rng.randint(1, 6))
        pulse = rng.randint(1, 8)
        high = rng.uniform(0.6, 1.0)
        step = [_clip(base + rng.uniform(0.0, 0.5)) for _ in subset]
        for j in range(min(pulse, n - k)):
            r = list(level)
            for i in subset:
                r[i] = high
            rows.append(r)
        k += pulse
        level = [base] * NM
        for i, v in zip(subset, step):
            level[i] = v
        for j in range(min(hold, n - k)):
            rows.append(list(level))
        k += hold
    return rows[:n]


def _rails(rng, n):
    """Each muscle on (1) or off (0) independently, held 1-8 steps at a time."""
    cols = []
    for _ in range(NM):
        col, on = [], rng.random() < 0.5
        while len(col) < n:
            col += [1.0 if on else 0.0] * rng.randint(1, 8)
            on = not on
        cols.append(col[:n])
    return [[cols[i][k] for i in range(NM)] for k in range(n)]


def _sweeps(rng, n):
    """Slow sinusoidal sweeps of antagonist pairs (LR/MR, SR/IR, SO/IO), both eyes."""
    pairs = [(0, 1), (2, 3), (4, 5)]
    rows = []
    params = []
    for eye in range(0, NM - 5, 6):
        for a, b in pairs:
            params.append((eye + a, eye + b, rng.uniform(0.4, 3.0), rng.uniform(0, 2 * math.pi),
                           rng.uniform(0.05, 0.3), rng.uniform(0.1, 0.45)))
    for k in range(n):
        r = [0.0] * NM
        t = k * DT
        for a, b, period, phase, lo, amp in params:
            s = math.sin(2 * math.pi * t / period + phase)
            r[a] = _clip(lo + amp * (1 + s))
            r[b] = _clip(lo + amp * (1 - s))
        rows.append(r)
    return rows


def _cocontract(rng, n):
    """A high co-contraction level on every muscle with OU noise on top."""
    level = rng.uniform(0.3, 0.8)
    return _ou(rng, n, rng.choice([0.02, 0.05, 0.1]), level, rng.uniform(0.05, 0.2))


def _mix(rng, n):
    """Segments of the other kinds, one after another."""
    rows = []
    while len(rows) < n:
        m = rng.randint(20, 60)
        kind = rng.choice(["ou", "burst", "rail", "sweep", "co"])
        if kind == "ou":
            rows += _ou(rng, m, rng.choice([0.02, 0.05, 0.1, 0.2]), rng.uniform(0.1, 0.4), rng.uniform(0.1, 0.3))
        elif kind == "burst":
            rows += _bursts(rng, m, rng.uniform(0.0, 0.2))
        elif kind == "rail":
            rows += _rails(rng, m)
        elif kind == "sweep":
            rows += _sweeps(rng, m)
        else:
            rows += _cocontract(rng, m)
    return rows[:n]


def family_sequence(name):
    """Excitation rows of a family member, drawn from its name (kind_seed)."""
    kind, seed = name.rsplit("_", 1)
    rng = random.Random(f"ocular-family-{kind}-{int(seed)}")
    n = rng.randint(100, 300)
    return [[round(v, 4) for v in r] for r in _family_rows(kind, rng, n)]


def _family_rows(kind, rng, n):
    if kind == "ou":
        return _ou(rng, n, rng.choice([0.02, 0.05, 0.1, 0.2]), rng.choice([0.1, 0.2, 0.35]),
                   rng.choice([0.1, 0.2, 0.3]))
    if kind == "burst":
        return _bursts(rng, n, rng.uniform(0.0, 0.15))
    if kind == "rail":
        return _rails(rng, n)
    if kind == "sweep":
        return _sweeps(rng, n)
    if kind == "cocontract":
        return _cocontract(rng, n)
    if kind == "mix":
        return _mix(rng, n)
    sys.exit(f"unknown family kind {kind}")


# What the comparison reads (ocular validate): coordinates, tendon forces and
# the eye-centre and PoG markers. The family stores only these, gzipped.
def compared_columns(header, markers=None):
    """Coordinates, tendon forces and markers: the paper's eye-centre and PoG
    markers, or every marker in `markers`."""
    keep = []
    for i, h in enumerate(header):
        marker = h.rsplit(".", 1)[0] in markers if markers is not None else (
            h.endswith("Eye.x") or h.endswith("Eye.y") or h.endswith("Eye.z") or "POG." in h)
        if h == "time" or h.endswith(".tendon_force") or marker or ("." not in h):
            keep.append(i)
    return keep


def write_gz_csv(path, header, rows, digits=10):
    import gzip

    with gzip.open(path, "wt", newline="", compresslevel=9) as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.{digits}g}" for v in r])


def run_family(out_dir, model_path, names, a, markers):
    """The family members --only and --shard select, on `model_path`, into
    `out_dir` (compared columns only, gzipped)."""
    os.makedirs(out_dir, exist_ok=True)
    only = set(a.only.split(",")) if a.only else None
    k, n = (int(v) for v in a.shard.split("/"))
    for j, name in enumerate(family_names()):
        if (only and name not in only) or j % n != k:
            continue
        rows = family_sequence(name)
        write_csv(os.path.join(out_dir, f"{name}.excitations.csv"), names, rows)
        header, out = simulate(model_path, rows, names, a.accuracy)
        keep = compared_columns(header, markers)
        write_gz_csv(os.path.join(out_dir, f"{name}.opensim.csv.gz"), [header[i] for i in keep],
                     [[r[i] for i in keep] for r in out])
        print(name, len(rows), "steps", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=DEFAULT_MODEL)
    ap.add_argument("--excitations")
    ap.add_argument("--out")
    ap.add_argument("--accuracy", type=float, default=1e-8)
    ap.add_argument("--suite", metavar="DIR", help="write the excitation suite and its OpenSim outputs to DIR")
    ap.add_argument("--only", help="comma-separated suite or family entries to run")
    ap.add_argument("--family", metavar="DIR",
                    help="write the generated family (excitations and gzipped OpenSim outputs) to DIR")
    ap.add_argument("--model-family", metavar="DIR",
                    help="the family for --model (any model: muscles, coordinates and markers read from it) "
                         "into DIR, with the model as DIR/model.osim")
    ap.add_argument("--shard", default="0/1", help="K/N: run every N-th family member from the K-th")
    ap.add_argument("--write-v4", action="store_true", help="write models/EyeSkullModel_1_v4.osim")
    ap.add_argument("--compliant-suite", metavar="DIR",
                    help="write the elastic-tendon variants, their suite and OpenSim outputs to DIR")
    ap.add_argument("--statics", metavar="DIR",
                    help="write static-optimisation holds (ocular statics, then OpenSim from that pose) to DIR")
    ap.add_argument("--variants", metavar="DIR",
                    help="write the clinical variant sets (VARIANT_SETS), their sequences and OpenSim outputs to DIR")
    ap.add_argument("--ocular", default=os.path.join(ROOT, "target", "release", "ocular"),
                    help="the ocular binary --statics and --variants run")
    a = ap.parse_args()
    if a.statics:
        statics_cases(a.model, a.statics, a.ocular, a.accuracy)
    if a.variants:
        variant_cases(a.variants, a.ocular, a.accuracy, set(a.only.split(",")) if a.only else None)
    if a.write_v4:
        m = osim.Model(a.model)
        m.initSystem()
        m.printToXML(os.path.join(ROOT, "models", "EyeSkullModel_1_v4.osim"))
    if a.excitations:
        names, rows = read_excitations(a.excitations)
        header, out = simulate(a.model, rows, names, a.accuracy)
        write_csv(a.out, header, out)
    if a.suite:
        os.makedirs(a.suite, exist_ok=True)
        only = set(a.only.split(",")) if a.only else None
        for name, rows in suite().items():
            if only and name not in only:
                continue
            exc = os.path.join(a.suite, f"{name}.excitations.csv")
            write_csv(exc, MUSCLES, rows)
            header, out = simulate(a.model, rows, MUSCLES, a.accuracy)
            write_csv(os.path.join(a.suite, f"{name}.opensim.csv"), header, out)
            print(name, len(rows), "steps", flush=True)
    if a.family:
        run_family(a.family, a.model, MUSCLES, a, None)
    if a.model_family:
        # Any model: the family drawn for its muscle count, run on a copy
        # OpenSim can load; model.osim beside the references is the file as given.
        global NM
        os.makedirs(a.model_family, exist_ok=True)
        import shutil

        if os.path.abspath(a.model) != os.path.abspath(os.path.join(a.model_family, "model.osim")):
            shutil.copyfile(a.model, os.path.join(a.model_family, "model.osim"))
        loadable = loadable_copy(a.model, a.model_family)
        names = model_muscles(loadable)
        NM = len(names)
        m = osim.Model(loadable)
        markers = {m.getMarkerSet().get(i).getName() for i in range(m.getMarkerSet().getSize())}
        run_family(a.model_family, loadable, names, a, markers)
        os.remove(loadable)
    if a.compliant_suite:
        only = set(a.only.split(",")) if a.only else None
        with open(a.model) as f:
            text = f.read()
        for kind in COMPLIANT_VARIANTS:
            d = os.path.join(a.compliant_suite, kind)
            os.makedirs(d, exist_ok=True)
            model_path = os.path.join(d, "model.osim")
            with open(model_path, "w") as f:
                f.write(compliant_variant(text, kind))
            if not only:
                with open(os.path.join(d, "equilibrium.csv"), "w", newline="") as f:
                    w = csv.writer(f)
                    w.writerow(["case", "muscle", "activation", "length", "fiber_length", "tendon_force"])
                    for r in equilibrium(model_path):
                        w.writerow(r[:2] + [f"{v:.15g}" for v in r[2:]])
            for name, rows in compliant_suite().items():
                if only and f"{kind}/{name}" not in only:
                    continue
                write_csv(os.path.join(d, f"{name}.excitations.csv"), MUSCLES, rows)
                header, out = simulate(model_path, rows, MUSCLES, a.accuracy)
                write_csv(os.path.join(d, f"{name}.opensim.csv"), header, out)
                print(kind, name, len(rows), "steps", flush=True)

if __name__ == "__main__":
    main()
