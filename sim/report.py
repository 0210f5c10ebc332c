"""``sim grasp``'s metrics and report: success per scenario beside seed 001's Table 4.3, per
object and failure reason (Figs 4.4–4.13), success against target visibility (Figs
4.14–4.15) and segmentation moves per success (Table 4.5).

:func:`summarise` turns trial results (:meth:`clutterkit.sim.trial.TrialResult.to_dict`)
into the metrics dict ``{"scenarios": {name: {"trials", "successes", "success_rate",
"thesis_success_rate", "failures": {reason: n}, "per_object": {name: {"trials",
"successes", "failures": {reason: n}}}, "visibility": [{"bin": "0-10", "trials",
"successes"}, ...], "segmentation_moves", "moves_per_success", "grasp_attempts", "perception": {"matched",
"wrong", "missed"}, "detection_match_rate", "perception_failures", "grasping_failures",
"failures_by_cause": {"perception": {reason: n}, "grasping": {reason: n}}}}, ...}``;
:func:`build_report` wraps it in the evaluator's report model
(:mod:`clutterkit.evaluate.render`), which writes ``metrics.json``, ``report.md`` and
``report.html``.

Perception against grasping (:mod:`clutterkit.sim.trial`): a trial's ``perception`` is
``matched`` when every target detection it acted on had mask IoU ≥ 0.5 with the target's
true visible mask, ``wrong`` when one had less, ``missed`` when the target was never
detected. A failed trial counts as a perception failure unless ``matched``, else as a
grasping failure; ``detection_match_rate`` is the matched share of all trials. With the
``gt`` detector every detection is the true mask, so a perception failure there only means
the target was never visible enough to be seen.
"""

from __future__ import annotations

from collections import Counter

from clutterkit.evaluate.figures import new_figure, png_bytes
from clutterkit.evaluate.render import Figure, Report, Section, Table, fmt
from clutterkit.sim.trial import FAILURES
from clutterkit.synth.grasp_world import SCENARIOS

THESIS_SUCCESS = {"isolated": 0.94, "packed": 0.89, "piled": 0.85, "cluttered": 0.80}
"""Table 4.3 of seed 001: success rate per scenario."""
THESIS_TRIALS = {"isolated": 160, "packed": 160, "piled": 150, "cluttered": 30}
"""Table 4.3: experiments per scenario."""
THESIS_MOVES_PER_SUCCESS = {"packed": 0.3, "piled": 0.4, "cluttered": 2.5}
"""Table 4.5: average segmentation moves per successful experiment."""
PERCEPTION = ("matched", "wrong", "missed")
"""A trial's perception outcomes (module doc)."""


def _visibility_bins(trials: list[dict]) -> list[dict]:
    bins = []
    for lo in range(0, 100, 10):
        inside = [t for t in trials
                  if lo <= 100 * t["visibility"] < lo + 10 or (lo == 90 and t["visibility"] >= 1)]
        bins.append({"bin": f"{lo}-{lo + 10}", "trials": len(inside),
                     "successes": sum(t["success"] for t in inside)})
    return bins


def summarise(results: list[dict]) -> dict:
    """Per-scenario metrics of trial ``results`` (module doc), scenarios in §4.4 order."""
    out = {}
    for scenario in SCENARIOS:
        trials = [r for r in results if r["scenario"] == scenario]
        if not trials:
            continue
        n = len(trials)
        successes = sum(t["success"] for t in trials)
        failures = Counter(t["failure"] for t in trials if t["failure"])
        per_object = {}
        for t in trials:
            entry = per_object.setdefault(t["target"], {"trials": 0, "successes": 0,
                                                        "failures": dict.fromkeys(FAILURES, 0)})
            entry["trials"] += 1
            entry["successes"] += int(t["success"])
            if t["failure"]:
                entry["failures"][t["failure"]] += 1
        moves = sum(t["segmentation_moves"] for t in trials)
        perception = Counter(t["perception"] for t in trials)
        by_cause = {"perception": dict.fromkeys(FAILURES, 0), "grasping": dict.fromkeys(FAILURES, 0)}
        for t in trials:
            if t["failure"]:
                cause = "grasping" if t["perception"] == "matched" else "perception"
                by_cause[cause][t["failure"]] += 1
        out[scenario] = {
            "trials": n, "successes": successes, "success_rate": successes / n,
            "thesis_success_rate": THESIS_SUCCESS[scenario],
            "thesis_trials": THESIS_TRIALS[scenario],
            "failures": {f: failures.get(f, 0) for f in FAILURES},
            "per_object": dict(sorted(per_object.items())),
            "visibility": _visibility_bins(trials),
            "segmentation_moves": moves,
            "moves_per_success": moves / successes if successes else None,
            "thesis_moves_per_success": THESIS_MOVES_PER_SUCCESS.get(scenario),
            "grasp_attempts": sum(t["grasp_attempts"] for t in trials),
            "perception": {p: perception.get(p, 0) for p in PERCEPTION},
            "detection_match_rate": perception.get("matched", 0) / n,
            "perception_failures": sum(by_cause["perception"].values()),
            "grasping_failures": sum(by_cause["grasping"].values()),
            "failures_by_cause": by_cause,
        }
    return out


def _bars(labels: list[str], series: dict[str, list[float]], ylabel: str, title: str,
          dpi: int, stacked: bool = False) -> bytes:
    fig = new_figure(max(6.4, 0.45 * len(labels) + 2), 3.6)
    ax = fig.add_subplot(111)
    width = 0.8 if stacked else 0.8 / max(len(series), 1)
    bottom = [0.0] * len(labels)
    for j, (name, values) in enumerate(series.items()):
        xs = [i if stacked else i - 0.4 + width * (j + 0.5) for i in range(len(labels))]
        ax.bar(xs, values, width, bottom=bottom if stacked else None, label=name)
        if stacked:
            bottom = [b + v for b, v in zip(bottom, values, strict=True)]
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels(labels, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if len(series) > 1:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return png_bytes(fig, dpi)


def _scenario_section(name: str, m: dict, dpi: int) -> Section:
    objects = list(m["per_object"])
    rows = [[o, e["trials"], e["successes"], fmt(e["successes"] / e["trials"], 1, percent=True)]
            + [e["failures"][f] for f in FAILURES] for o, e in m["per_object"].items()]
    per_object = Table(f"{name}_per_object", f"{name}: success and failure reasons per target "
                       "object (Figs 4.4–4.13)", ["Target", "Trials", "Successes", "Success %",
                                                  *FAILURES], rows)
    vis = Table(f"{name}_visibility", f"{name}: success against target visibility after the "
                "scene was built (Figs 4.14–4.15)", ["Visible %", "Trials", "Successes"],
                [[b["bin"], b["trials"], b["successes"]] for b in m["visibility"]])
    rates = [e["successes"] / e["trials"] for e in m["per_object"].values()]
    figures = [
        Figure(f"{name}_objects", f"{name}: success rate per target object",
               _bars(objects, {"success rate": rates}, "success rate", name, dpi)),
        Figure(f"{name}_failures", f"{name}: failure reasons per target object",
               _bars(objects, {f: [e["failures"][f] for e in m["per_object"].values()]
                               for f in FAILURES}, "failed trials", name, dpi, stacked=True)),
        Figure(f"{name}_visibility", f"{name}: trials and successes per visibility bin",
               _bars([b["bin"] for b in m["visibility"]],
                     {"trials": [b["trials"] for b in m["visibility"]],
                      "successes": [b["successes"] for b in m["visibility"]]},
                     "trials", name, dpi)),
    ]
    return Section(f"Scenario {name}", tables=[per_object, vis], figures=figures)


def build_report(metrics: dict, dpi: int = 90) -> Report:
    """The report of ``metrics`` (``{"scenarios": summarise(...), "detector", "grasper",
    "trials_per_second", ...}``)."""
    scen = metrics["scenarios"]
    summary = Table("success", "Success rate per scenario beside seed 001 Table 4.3",
                    ["Scenario", "Trials", "Success %", "Thesis trials", "Thesis success %"],
                    [[s, m["trials"], fmt(m["success_rate"], 1, percent=True), m["thesis_trials"],
                      fmt(m["thesis_success_rate"], 1, percent=True)] for s, m in scen.items()])
    failures = Table("failures", "Failure reasons per scenario (Table 4.2)", ["Scenario", *FAILURES],
                     [[s, *(m["failures"][f] for f in FAILURES)] for s, m in scen.items()])
    moves = Table("moves", "Segmentation moves per success beside Table 4.5",
                  ["Scenario", "Trials", "Successes", "Segmentation moves", "Per success",
                   "Thesis per success"],
                  [[s, m["trials"], m["successes"], m["segmentation_moves"],
                    fmt(m["moves_per_success"], 2), fmt(m["thesis_moves_per_success"], 2)]
                   for s, m in scen.items()])
    causes = Table("causes", "Perception against grasping: target detection per trial (mask "
                   "IoU ≥ 0.5 with the true visible mask) and failures by cause",
                   ["Scenario", "Trials", "Detection matched", "Wrong object", "Never detected",
                    "Perception failures", "Grasping failures", "Success %"],
                   [[s, m["trials"], m["perception"]["matched"], m["perception"]["wrong"],
                     m["perception"]["missed"], m["perception_failures"],
                     m["grasping_failures"], fmt(m["success_rate"], 1, percent=True)]
                    for s, m in scen.items()])
    split = Table("failures_by_cause", "Failure reasons (Table 4.2) split by cause",
                  ["Scenario", "Cause", *FAILURES],
                  [[s, cause, *(m["failures_by_cause"][cause][f] for f in FAILURES)]
                   for s, m in scen.items() for cause in ("perception", "grasping")])
    text = (f"Detector: {metrics.get('detector')}; grasper: {metrics.get('grasper')}; "
            f"objects: {metrics.get('objects')}; seed {metrics.get('seed')}; "
            f"{metrics.get('trials_per_second', 0):.3f} trials/s with "
            f"{metrics.get('workers')} workers.")
    if metrics.get("detector") == "gt":
        text += ("\n\nOracle detector: it sees every object with at least a few visible pixels "
                 "and never loses confidence, so a perception failure here only means the "
                 "target was never visible enough to be seen; every other failure is a "
                 "grasping, pushing or physics error.")
    else:
        ckpt = metrics.get("detector_checkpoint") or {}
        text += (f"\n\nDetector run: checkpoint {ckpt.get('path')} (step {ckpt.get('step')}); "
                 f"starting confidence {metrics.get('threshold')}, lowered "
                 "by 0.1 after each empty look following a move to the recognition area "
                 "(Algorithm 2). A failure is a perception failure when the target was never "
                 "detected or an object other than the target (mask IoU < 0.5 with its true "
                 "visible mask) was taken for it; otherwise a grasping failure.")
    if metrics.get("grasper") == "gt":
        text += ("\n\nOracle grasper: grasps are the best simulated antipodal labels inside the "
                 "grasp region, each tested on the object alone before it is tried.")
    sections = [Section("Summary", text=text, tables=[summary, failures, causes, split, moves])]
    sections += [_scenario_section(s, m, dpi) for s, m in scen.items()]
    return Report("Target-driven grasping in simulation (seed 001)", metrics, sections)
