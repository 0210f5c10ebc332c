"""Claims and seed tables: our numbers beside the source work's, and whether they reproduce.

:func:`judge_claim` turns a :class:`~clutterkit.experiment.recipe.ClaimSpec` and our targets
into one JSON-able record of ``results.json``: ours, the seed's, the difference, reproduced
true/false (None when a number is missing) and one plain sentence. The rule per kind:

- ``difference``: value = a − b; reproduced when it has the sign of the seed's a − b;
- ``ratio``: value = a / b; reproduced when it is on the same side of 1 as the seed's;
- ``close``: value = a − b; reproduced when ``|value| ≤ tolerance``;
- ``at_least``: value = a; reproduced when ``value ≥ seed_a − tolerance``;

and, when the claim has a ``floor``, only if a (and b) reach it.
"""

from __future__ import annotations

import math

from clutterkit.experiment.metrics import Target, metric_value
from clutterkit.experiment.recipe import TIMING_METRICS, ClaimSpec, SeedTable, parse_metric


def _num(value: float | None, digits: int = 4) -> str:
    return "n/a" if value is None else f"{value:.{digits}g}"


def _is_timing(expr: str) -> bool:
    return parse_metric(expr, "metric")[0] in TIMING_METRICS


def judge_claim(claim: ClaimSpec, targets: dict[str, Target]) -> dict:
    """The ``results.json`` record of ``claim`` on ``targets`` (name → :class:`Target`)."""
    a = metric_value(targets.get(claim.a.target), claim.a.metric, f"claims.{claim.id}.a")
    b = None if claim.b is None else metric_value(targets.get(claim.b.target), claim.b.metric,
                                                  f"claims.{claim.id}.b")
    ours, seed = None, None
    if claim.kind in ("difference", "close"):
        seed = claim.seed_a - claim.seed_b
        ours = None if a is None or b is None else a - b
    elif claim.kind == "ratio":
        seed = claim.seed_a / claim.seed_b
        ours = None if a is None or b is None or b == 0 else a / b
    else:
        seed, ours = claim.seed_a, a
    reproduced: bool | None
    if ours is None or not math.isfinite(ours):
        reproduced, ours = None, None
    elif claim.kind == "difference":
        reproduced = ours != 0 and (ours > 0) == (seed > 0)
    elif claim.kind == "ratio":
        reproduced = ours != 1 and (ours > 1) == (seed > 1)
    elif claim.kind == "close":
        reproduced = abs(ours) <= claim.tolerance
    else:
        reproduced = ours >= claim.seed_a - claim.tolerance
    below_floor = reproduced is not None and claim.floor is not None and any(
        v < claim.floor for v in (a, b) if v is not None)
    if below_floor:
        reproduced = False
    a_name = f"{claim.a.target} {claim.a.metric}"
    b_name = "" if claim.b is None else f"{claim.b.target} {claim.b.metric}"
    return {
        "id": claim.id, "statement": claim.statement, "source": claim.source,
        "kind": claim.kind, "a": {"target": claim.a.target, "metric": claim.a.metric,
                                  "ours": a, "seed": claim.seed_a},
        "b": None if claim.b is None else {"target": claim.b.target, "metric": claim.b.metric,
                                           "ours": b, "seed": claim.seed_b},
        "ours": ours, "seed": seed,
        "difference": None if ours is None else ours - seed,
        "tolerance": claim.tolerance, "reproduced": reproduced,
        "timing": _is_timing(claim.a.metric) or (claim.b is not None
                                                  and _is_timing(claim.b.metric)),
        "floor": claim.floor, "below_floor": below_floor,
        "sentence": _sentence(claim, ours, seed, reproduced, a_name, b_name, below_floor),
    }


def _sentence(claim: ClaimSpec, ours, seed, reproduced, a_name: str, b_name: str,
              below_floor: bool = False) -> str:
    """One plain sentence: the claim, reproduced in direction or not, with both numbers."""
    what = {"difference": f"{a_name} − {b_name}", "ratio": f"{a_name} / {b_name}",
            "close": f"{a_name} − {b_name}", "at_least": a_name}[claim.kind]
    if reproduced is None:
        return (f"Not decided: {what} could not be computed from this run "
                f"(seed {claim.source}: {_num(seed)}).")
    verdict = "Reproduced in direction" if reproduced else "Not reproduced"
    rule = {"difference": "same sign as the seed's",
            "ratio": "same side of 1 as the seed's",
            "close": f"within ±{claim.tolerance:g}",
            "at_least": f"at least the seed's {_num(claim.seed_a)} − {claim.tolerance:g}"}
    floor = (f"; but {a_name}{' or ' + b_name if b_name else ''} is below the floor "
             f"{claim.floor:g} the claim needs to mean anything") if below_floor else ""
    return (f"{verdict}: {claim.statement} — ours {what} = {_num(ours)}, seed "
            f"({claim.source}) {_num(seed)}; rule: {rule[claim.kind]}{floor}.")


def seed_table_rows(table: SeedTable, targets: dict[str, Target]) -> list[dict]:
    """The rows of ``table`` with ours beside the seed's: ``[{"label", "seed": [...],
    "target", "ours": [...] | None}]`` (ours None for a row with no target)."""
    rows = []
    for row in table.rows:
        ours = None
        if row.target is not None:
            metrics = row.metrics if row.metrics is not None else table.metrics
            ours = [None if m == "-" else metric_value(targets.get(row.target), m,
                                                       f"seed_tables.{table.id}")
                    for m in metrics]
        rows.append({"label": row.label, "target": row.target, "seed": list(row.values),
                     "ours": ours})
    return rows
