"""Write the summary that opens bench/RESULTS.md from the key figures the benchmarks saved.

Run it after the benchmarks (bench/results/*.json); each claim of the paper
gets one line saying whether it held on our data and by how much.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_JSON  # noqa: E402
from results_md import write_section  # noqa: E402
from seed_tables import verdicts_text  # noqa: E402
from stats import interval_text, verdict  # noqa: E402

from eposenet_core.data.camera_world.worlds import CONDITIONS, WORLDS  # noqa: E402


def load(name):
    path = RESULTS_JSON / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def held(flag: bool) -> str:
    return "held" if flag else "did NOT hold"


def claim(name: str, figures: dict) -> str:
    """'position ... : verdict; orientation ... : verdict' from a saved {position, orientation} interval pair."""
    return (f"{name}: " if name else "") + verdicts_text(figures, emphasis="")


def sweep_lines(title: str, data: dict, what: str, rows) -> list:
    """A claim's summary lines: its protocol, seeds and CPU time, then one line per (label, claims)."""
    lines = [f"- **{title}** ({data['protocol']} protocol, {len(data['seeds'])} seeds, {data['cpu_s']:.0f} "
             f"CPU s), {what}:"]
    for label, claims in rows:
        lines.append(f"  - {label}: " + " | ".join(claim(name, data["intervals"][key]) for name, key in claims))
    return lines


def pair_rows(data: dict) -> list:
    """('A vs B', [('', key)]) per saved interval key 'a_minus_b', with the models' labels."""
    labels = data["labels"]
    return [(f"{labels[a]} vs {labels[b]}", [("", key)]) for key in data["intervals"]
            for a, b in [key.split("_minus_")]]


def lookup_for_scale(data: dict, name: str) -> str:
    """'the thumbnail lookup X m / Y deg; NAME (label) X m / Y deg (mean of seeds)' for a sweep's model ``name``."""
    nn = data["baselines"]["nearest neighbour (16x12 px)"]
    means = data["means"][name]
    return (f"the nearest-neighbour baseline (16x12 px thumbnails) {nn['median_position_m']:.3f} m / "
            f"{nn['median_orientation_deg']:.2f} deg; {data['labels'][name]} {means[0]:.3f} m / {means[1]:.2f} deg "
            "(mean of seeds)")


def fraction_rows(intervals: dict) -> list:
    """('V vs B', [(fraction, key)]) per pair, from data_efficiency's keys 'V minus B, F%' in their saved order."""
    rows: dict = {}
    for key in intervals:
        pair, fraction = key.rsplit(", ", 1)
        rows.setdefault(pair.replace(" minus ", " vs "), []).append((fraction, key))
    return list(rows.items())


def world_lines() -> list:
    """Per camera-like world: the refined pose (published without a map) against the 16x12 lookup, and the
    geometric pose (published with the export's default map) against the 16x12 lookup where its run measured
    it, the refined pose and the hloc-like baseline, per condition (bench/camera_worlds.py, bench/geometric.py)."""
    lines = []
    for world in WORLDS:
        c, g = load(f"camera_world_{world}"), load(f"geometric_{world}")
        if c:
            lines.append(f"- **Camera-like world `{world}`** ({c['seeds']} seeds, {c['cpu_s']:.0f} CPU s), the "
                         "refined pose (what a file without a map publishes) minus the 16x12 lookup:")
            lines += [f"  - {condition}: {claim('', c['intervals'][condition])}" for condition in CONDITIONS
                      if condition in c["intervals"]]
        if g:
            versus = [o for o in ("lookup16x12", "refined", "hloc_like") if f"same_minus_{o}" in g["intervals"]]
            names = {"lookup16x12": "the 16x12 lookup", "refined": "the refined pose",
                     "hloc_like": "the hloc-like baseline (same features and PnP, candidates from the 16x12 lookup)"}
            lines.append(f"- **Geometric pose on `{world}`** (what the export's default map publishes; {g['seeds']} "
                         "seeds), minus " + " | minus ".join(names[o] for o in versus) + ":")
            lines += [f"  - {condition}: " + " | ".join(claim('', g['intervals'][f'{condition}_minus_{o}'])
                                                        for o in versus)
                      for condition in CONDITIONS if f"{condition}_minus_refined" in g["intervals"]]
    f = load("geometric_fallback")
    if f:
        lines.append(f"- **Geometric pose where features are scarce** (built-in room, {len(f['seeds'])} seeds), "
                     "minus the refined pose | minus the hloc-like baseline; never worse than the refined pose is "
                     "the target:")
        rolls = sorted({key.rsplit("_minus_", 1)[0] for key in f["intervals"]})
        lines += [f"  - {roll}: {claim('', f['intervals'][f'{roll}_minus_refined'])} | "
                  f"{claim('', f['intervals'][f'{roll}_minus_hloc_like'])}" for roll in rolls]
    return lines


def within(values: list, low: float, high: float) -> str:
    """'a/b/c (met)' or '(missed)': every seed's value against the target band [low, high]; a seed with no value
    (nan: no frame to measure, such as no AMCL seed sent) reads 'none' and misses."""
    met = all(low <= v <= high for v in values)
    return "/".join("none" if math.isnan(v) else f"{v:.2f}" for v in values) + (" (met)" if met else " (missed)")


def covariance_lines() -> list:
    """Per camera-like world trained with --uncertainty: what robot_localization and AMCL meet in the published
    covariance on the test route (`same`), issue 35's targets; without a map (the refined pose,
    bench/camera_worlds.py) and with the export's default map (bench/geometric.py)."""
    lines = []
    paths = [(path, prefix, label) for prefix, label in (("camera_world_", "without a map"),
                                                         ("geometric_", "with the default map"))
             for path in sorted(RESULTS_JSON.glob(f"{prefix}*uncertainty*.json"))]
    for path, prefix, label in paths:
        c = load(path.stem)
        same = (c.get("sigma") or {}).get("same", {})
        if "pose squared / d" not in same:
            continue  # a section from before the EKF figures
        lines.append(
            f"- **The published covariance on `{path.stem.removeprefix(prefix)}`, {label}** ({c['seeds']} seeds, "
            f"test route `same`, every seed): 6-D squared distance / 6 {within(same['pose squared / d'], 0.7, 1.5)}, "
            f"rejected at the stated 95% threshold {within(same['pose rejected'], 0.02, 0.08)}; x, y, yaw: "
            f"{within(same['planar squared / d'], 0.7, 1.5)}, {within(same['planar rejected'], 0.02, 0.08)}; "
            f"AMCL seeds inside 3 sigma {within(same['seeds inside 3 sigma'], 0.99, 1.0)}; the most confident "
            f"third inside the 95% ball, position {within(same['position confident third'], 0.9, 1.0)}, "
            f"orientation {within(same['orientation confident third'], 0.9, 1.0)}"
            + (f"; AUROC against an unseen scene, position {within(same['position AUROC unseen'], 0.9, 1.0)}"
               if "position AUROC unseen" in same else "") + ".")
    return lines


def fusion_lines() -> list:
    """Per camera-like world section: the published position and orientation, each over the better of the model's
    own lookup and its regression per condition (issue 35: at most 1.05)."""
    lines = []
    for path in sorted(RESULTS_JSON.glob("camera_world_*.json")):
        c = load(path.stem)
        length = f"{c['epochs']} epochs" if c.get("epochs") else "default length"

        def ratio(m: dict, axis: int) -> str:
            return f"{m['refined'][axis] / min(m['lookup'][axis], m['regression'][axis]):.2f}"

        ratios = ", ".join(f"{condition} {ratio(m, 0)} / {ratio(m, 1)}" for condition, m in c["means"].items())
        lines.append(f"  - `{path.stem.removeprefix('camera_world_')}` ({length}): {ratios}")
    return ["- **The published pose over the better of the model's own lookup and its regression**, position / "
            "orientation (bench/camera_worlds.py, mean of seeds' medians; target at most 1.05):",
            *lines] if lines else []


def gate_lines() -> list:
    """Per run length that bench/lookup_gate.py answered: the published pose with the lookup gate minus without
    it, per world and condition."""
    lines = []
    for path in sorted(RESULTS_JSON.glob("lookup_gate*.json")):
        g = load(path.stem)
        length = f"{g['epochs']} epochs" if g.get("epochs") else "default length"
        lines.append(f"- **The lookup gate** ({g['gate_deg']:g} deg, {length}, {len(g['seeds'])} seeds, paired), the "
                     "published pose with it minus without:")
        lines += [f"  - {key}: {claim('', figures)}" for key, figures in g["intervals"].items()]
    return lines


def main() -> int:
    lines = ["## Summary", "", "Generated by `bench/summary.py` from the figures the benchmarks below saved. "
             "A verdict is 'held' when the 95% interval of the difference (the wider of a bootstrap over seeds and "
             "test frames and a t interval over the per-seed medians: Welch's across models, paired where one "
             "trained model answers both sides) "
             "lies on the paper's side of zero, 'contradicted' when it lies on the other side, "
             "'inconclusive' when it spans zero. Each difference is the first model named minus the second "
             "(\"A vs B\" is A minus B; some pairs set two E-PoseNet variants against each other): negative "
             "means the first has the lower error.", ""]
    r = load("retrieval")
    if r and "claims" in r:
        lines += sweep_lines("Retrieval-refined pose", r, "the default model's answers against the lookups",
                             [(text, [("", key)]) for key, text in r["claims"].items()])
    recipe = load("default_recipe")
    if recipe:
        lines += sweep_lines("The trainer's defaults", recipe, "on a scene no default was tuned on",
                             pair_rows(recipe))
        for name in ("default", "default_refined"):
            if name in recipe["seed_sd"]:
                sd = recipe["seed_sd"][name]
                lines.append(f"  - For scale: {lookup_for_scale(recipe, name)}; its seed-to-seed sd {sd[0]:.3f} m / "
                             f"{sd[1]:.2f} deg.")
    short = load("short_run")
    if short:
        lines += sweep_lines("Both heads in a 40-epoch run", short, "at the sizes of issue 19's new-user trial",
                             pair_rows(short))
    rec = load("recipe")
    if rec:
        options = {"ema": "--ema 0.99", "jitter": "--colour-jitter 0.3"}
        tests = {"clean": "test frames", "lighting": "under the lighting shift"}
        lines += sweep_lines("Training recipe", rec, "each option minus the plain recipe",
                             [(f"{options[o]}, {answer}, {tests[t]}", [("", key)])
                              for key in rec["intervals"] for o, t, answer in [key.split(":")]])
    t = load("train_synthetic")
    if t and "intervals" in t:
        lines += sweep_lines("Accuracy", t, "E-PoseNet against each baseline and its variants against each other",
                             pair_rows(t))
        if "baselines" in t:
            best = min(t["means"], key=lambda n: t["means"][n][0])
            lines.append(f"  - For scale: {lookup_for_scale(t, best)}, the best learned model.")
    for name in ("group_order", "data_efficiency"):
        old = load(name)
        if old and "intervals" not in old:
            lines.append(f"- **{name.replace('_', ' ').capitalize()}**: its section below is still the earlier "
                         f"single-seed sweep, which gives no verdict; `python bench/{name}.py --resume` replaces it.")
    g = load("group_order")
    if g and "intervals" in g:
        lines += sweep_lines("Group order", g, "each N against N=1 of its sweep",
                             [(sweep, [(f"N={n}", f"{sweep}: N={n} minus N=1") for n in (2, 4, 8, 16)])
                              for sweep in ("parameters fixed", "channels fixed")])
    d = load("data_efficiency")
    if d and "intervals" in d:
        lines += sweep_lines("Data efficiency", d, "N=8 against each baseline at each fraction of the frames",
                             fraction_rows(d["intervals"]))
    u = load("uncertainty")
    if u:
        f = {k: float(np.mean(v)) for k, v in u["figures"].items()}
        lines.append(f"- **Per-frame uncertainty** ({u['protocol']} protocol, {len(u['seeds'])} seeds, "
                     f"{u['cpu_s']:.0f} CPU s; means over seeds): position inside 1/2/3 sigma "
                     f"{f['position_coverage_1']:.2f} / "
                     f"{f['position_coverage_2']:.2f} / {f['position_coverage_3']:.2f} (nominal 0.20 / 0.74 / 0.97)"
                     + (f", inside the 95% ball {f['position_coverage_95']:.2f} (maximum likelihood "
                        f"{f['ml_position_coverage_95']:.2f})" if "position_coverage_95" in f else "")
                     + (f"; the best factor fitted on the test frames themselves still misses one of the 1/2/3 sigma "
                        f"levels by {f['position_best_gap']:.3f} (target 0.05)" if "position_best_gap" in f else "")
                     + "; "
                     f"NLL {f['position_nll']:.2f} vs {f['position_nll_constant']:.2f} for the best constant; the 50% "
                     f"most confident frames' median error {f['position_confident_half_ratio']:.2f}x all frames' "
                     f"(target <= 0.7"
                     + (f"; ranked by their own errors {f['position_confident_half_bound']:.2f}x"
                        if "position_confident_half_bound" in f else "")
                     + f"); AUROC against an unseen scene {f['position_auroc_unseen']:.2f} (target >= 0.9).")
        if "refined_figures" in u:
            r = {k: float(np.mean(v)) for k, v in u["refined_figures"].items()}
            lines.append(f"  - Retrieval-refined, sigma widened by the regression-retrieval disagreement: position "
                         f"inside the 95% ball {r['position_coverage_95']:.2f}, NLL {r['position_nll']:.2f} vs "
                         f"{r['position_nll_constant']:.2f} for the best constant; AUROC against an unseen scene "
                         f"{r['position_auroc_unseen']:.2f} / {r['orientation_auroc_unseen']:.2f} (position / "
                         f"orientation), against the lighting shift {r['lighting_position_auroc']:.2f} / "
                         f"{r['lighting_orientation_auroc']:.2f}; inside the 95% ball under lighting "
                         f"{r['lighting_position_coverage_95']:.2f}.")
    roll = load("roll_augmentation")
    if roll and "intervals" in roll:
        iv = roll["intervals"]
        a, b = roll["n8_eq_roll180"], roll["n1_mlp_aug_roll180"]
        d_pos, d_ori = iv["n8_eq_minus_n1_aug_position_180"], iv["n8_eq_minus_n1_aug_orientation_180"]
        r_pos, r_ori = iv["n8_eq_position_ratio_180_10"], iv["n8_eq_orientation_ratio_180_10"]
        lines.append(f"- **Roll beyond the training data** (trained within +/-10 deg, tested at +/-180, "
                     f"{len(roll['seeds'])} seeds): N=8 equivariant head {a['median_position_m']:.3f} m / "
                     f"{a['median_orientation_deg']:.1f} deg vs N=1 taught roll by --roll-augment 180 "
                     f"{b['median_position_m']:.3f} m / {b['median_orientation_deg']:.1f} deg; difference "
                     f"{interval_text(*d_pos, ' m')} ({verdict(d_pos[1], d_pos[2])}), "
                     f"{interval_text(*d_ori, ' deg', 1)} ({verdict(d_ori[1], d_ori[2])}). Its own +/-180 over "
                     f"+/-10 errors: {r_pos[0]:.2f}x position, {r_ori[0]:.2f}x orientation (target <= 1.2x: "
                     f"{verdict(r_pos[1], r_pos[2], 1.2)}, {verdict(r_ori[1], r_ori[2], 1.2)}).")
    lines += world_lines()
    lines += covariance_lines()
    lines += fusion_lines()
    lines += gate_lines()
    s = load("size_speed")
    if s:
        p, lat = s["params"], s["latency_ms"]
        ratio = p["8"]["backbone_trainable"] / p["1"]["backbone_trainable"]
        tr = s["train_images_per_s"]
        lines.append(f"- **About 1/N of the parameters** {held(ratio < 0.2)}: backbone {ratio:.3f} of N=1's "
                     f"trainable parameters, identical exported size.")
        n8, default8 = lat["exported N=8, 3x3 kernels"], lat["exported N=8, e2wrn 5x5 kernels (the default)"]
        lines.append(f"- **Similar inference cost** {held(n8 / lat['exported N=1'] < 1.2)}: "
                     f"exported N=8 {n8:.1f} ms vs N=1 {lat['exported N=1']:.1f} ms at batch 1 (both 3x3 kernels); "
                     f"the escnn model in eval mode takes {lat['escnn N=8 (eval mode), 3x3 kernels']:.1f} ms. The "
                     f"trainer's default N=8, with e2wrn's 5x5 kernels, takes {default8:.1f} ms "
                     f"({default8 / n8:.2f}x the 3x3 model).")
        key8 = next(k for k in tr if k.startswith("n8_w1.0"))
        key1 = key8.replace("n8", "n1")
        speed = tr[key8] / tr[key1]
        # one timing run each: a ratio within 5% of 1 is not a difference this machine can show
        verdict_text = "no difference shown (within 5%)" if abs(speed - 1) < 0.05 else held(speed < 1)
        lines.append(f"- **Equivariant training is slower**: {verdict_text}: "
                     f"{tr[key8]:.1f} vs {tr[key1]:.1f} images/s at full width ({speed:.2f}x, one timing run each).")
    write_section("summary", "\n".join(lines), first=True)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
