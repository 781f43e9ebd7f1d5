"""The paper's claims as data: each claim is a list of parts, each part one rule applied to named scenarios.

A `Claim` holds its id, the paper's statement and its `PartSpec`s; a `PartSpec` names a rule of
`RULES` (what is measured, which comparison, which test) and the scenarios it reads. The report
evaluates every claim of `CLAIMS` plus any registered with `register` or read from a claims file
(`load_claims`, `sweeps.report --claims FILE`), and writes the verdict rule from the rules the
claims use, so a user's study gets the same rules without editing the report's code:

    [{"id": "U1", "statement": "OF5's perturbed robots converge.",
      "parts": [{"rule": "converges", "a": ["OF5"], "group": "perturbed"}]}]

Every decided part carries the p-value of its decision; the claims table is one family,
corrected by Benjamini-Hochberg (the verdict) and by Holm (the stricter reading): a part decided
at 5 % uncorrected but not after correction is undecided in that corrected verdict; all three
verdicts are shown.

The rules are claims_rules.py (`RULES`, `PartSpec`, `Part`), the per-seed measurements
claims_measures.py, the thresholds and words claims_terms.py; this module holds the claims (the
paper's `CLAIMS`, a user's), their evaluation, and re-exports the names the report and its tables
read from here.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kuka_mjx.study import stats
from kuka_mjx.study.claims_measures import (
    converged,
    episodes_per_eval,
    excess_variance,
    first_eval,
    initial_eval,
    instability,
    plateaued,
    window,
)
from kuka_mjx.study.claims_rules import RULES, Part, PartSpec, Rule
from kuka_mjx.study.claims_terms import (
    BOTH,
    CONTRADICTED,
    CONVERGE_FRACTION,
    GROUPS,
    HOLDS,
    LAST_FRACTION,
    NO_DIFFERENCE,
    NOT_REPRODUCED,
    NOT_TESTED,
    PARTLY,
    PLATEAU_RISE,
    REPRODUCED,
    SENSITIVITY,
    STABILITY_MARGIN,
    SUCCESS_MIN,
    UNDECIDED,
)
from kuka_mjx.study.results import Study

__all__ = [  # the claims' API, and what it re-exports of claims_terms, claims_measures and claims_rules
    "ACTUATION_VS_SENSING", "BOTH", "CLAIMS", "CONTRADICTED", "CONVERGE_FRACTION", "COUNTS", "FIXED", "GROUPS",
    "HOLDS", "LAST_FRACTION", "NOT_REPRODUCED", "NOT_TESTED", "NO_DIFFERENCE", "PARTLY", "PLATEAU_RISE",
    "REPRODUCED", "RULES", "SENSITIVITY", "STABILITY_MARGIN", "SUCCESS_MIN", "UNDECIDED", "VARIABLE", "Claim",
    "ClaimResult", "Part", "PartSpec", "Rule", "claim_from_dict", "converged", "episodes_per_eval", "evaluate",
    "excess_variance", "first_eval", "initial_eval", "instability", "load_claims", "part", "plateaued",
    "register", "registered", "rule_text", "unregister", "window",
]  # fmt: skip


# -- the entries ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Claim:
    id: str
    statement: str
    parts: tuple[PartSpec, ...]


@dataclasses.dataclass
class ClaimResult:
    id: str
    statement: str
    parts: list[Part]
    specs: tuple[PartSpec, ...] = ()

    @staticmethod
    def _verdict(outcomes: Sequence[str]) -> str:
        tested = [o for o in outcomes if o != NOT_TESTED]
        if not tested:
            return NOT_TESTED
        if all(o == HOLDS for o in tested):
            return REPRODUCED if len(tested) == len(outcomes) else PARTLY
        if HOLDS in tested:
            return PARTLY
        return NOT_REPRODUCED if CONTRADICTED in tested else UNDECIDED

    @property
    def verdict(self) -> str:
        """The verdict after Benjamini-Hochberg over the claims table's parts."""
        return self._verdict([p.corrected or p.outcome for p in self.parts])

    @property
    def holm(self) -> str:
        """The verdict after Holm (family-wise) over the claims table's parts."""
        return self._verdict([p.holm or p.outcome for p in self.parts])

    @property
    def uncorrected(self) -> str:
        return self._verdict([p.outcome for p in self.parts])


# -- the paper's claims --------------------------------------------------------------------

COUNTS = (5, 15, 25)
VARIABLE = tuple(f"{k}{n}" for k in ("IV", "OV") for n in COUNTS)
FIXED = tuple(f"{k}{n}" for k in ("IF", "OF") for n in COUNTS)
ACTUATION_VS_SENSING = [("O" + i[1:], i) for i in [f"I{k}{n}" for k in "FV" for n in COUNTS]] + [
    ("OF15-large", "IF15-large"),
    ("OF25-multi", "IF25-multi"),
]


def _p(rule: str, a: Sequence[str] | str, b: Sequence[str] | str = (), group: str = "all") -> PartSpec:
    a = (a,) if isinstance(a, str) else tuple(a)
    b = (b,) if isinstance(b, str) else tuple(b)
    return PartSpec(rule, a, b, group)


CLAIMS: list[Claim] = [
    Claim("C1", "Without perturbations (base) the shared policy converges.", (_p("converges", "base"),)),
    Claim(
        "C2",
        "With fixed sensing errors (IF5, IF15, IF25) the network always converges.",
        tuple(_p("converges", n) for n in ("IF5", "IF15", "IF25")),
    ),
    Claim(
        "C3",
        "Variable sensing errors on 15 or 25 robots converge less stably (IV15/IV25 vs IF15/IF25 and vs base).",
        tuple(_p("less_stable", f"IV{n}", b) for n in (15, 25) for b in (f"IF{n}", "base")),
    ),
    Claim(
        "C4",
        "Small fixed actuation errors converge: OF5 and OF25, and OF15 at the small (0.005 m) magnitude on a "
        "policy that works for both subsets (a seed converges when both its groups do).",
        tuple(_p("converges", n, group=BOTH) for n in ("OF5", "OF25", "OF15")),
    ),
    Claim(
        "C5",
        "With large (0.015) fixed errors on half the robots, sensing (IF15-large) converges, actuation (OF15-large) "
        "does not.",
        (_p("converges", "IF15-large"), _p("not_converges", "OF15-large")),
    ),
    Claim(
        "C6",
        "With a different error on each of 25 robots (IF25-multi, OF25-multi) the system does not converge.",
        tuple(_p("not_converges", n) for n in ("IF25-multi", "OF25-multi")),
    ),
    Claim(
        "C7",
        "Actuation errors hurt more than sensing errors (all O* pooled vs the I* with the same count and "
        "magnitude, then each pair).",
        (_p("hurts_more", [a for a, _ in ACTUATION_VS_SENSING], [b for _, b in ACTUATION_VS_SENSING]),)
        + tuple(_p("hurts_more", a, b) for a, b in ACTUATION_VS_SENSING),
    ),
    Claim(
        "C8",
        "Variable perturbations (IV, OV) induce less stable convergence than fixed ones (IF, OF) and have the most "
        "effect on the ability to converge (Sec. V; conclusion).",
        (_p("less_stable", VARIABLE, FIXED), _p("converges_less_often", VARIABLE, FIXED)),
    ),
    Claim(
        "C9",
        "With variable sensing errors the network still converges (IV5, IV15, IV25); only large fractions "
        "(IV15: 50 %, IV25: 83 %) are more unstable, so IV5 is not less stable than base.",
        tuple(_p("converges", n) for n in ("IV5", "IV15", "IV25")) + (_p("not_less_stable", "IV5", "base"),),
    ),
    Claim(
        "C10",
        "As the two subsets' behaviour diverges the performance drops: OF15-large (0.015 m) below OF15 (0.005 m).",
        (_p("hurts_more", "OF15-large", "OF15"),),
    ),
    Claim(
        "C11",
        "OF15 (a small fixed actuation error on half the robots) converges even when the initial conditions are "
        "disadvantageous: its seeds whose initial policy is worst converge.",
        (_p("converges_from_bad_start", "OF15"),),
    ),
    Claim(
        "C12",
        "Half the robots perturbed is the worst case: K15 ends below K5 and below K25, for each kind K.",
        tuple(_p("hurts_more", f"{k}15", f"{k}{n}") for k in ("IF", "IV", "OF", "OV") for n in (5, 25)),
    ),
    Claim(
        "C13",
        "The number of perturbed robots matters: final success trends with the count (5 / 15 / 25), per kind.",
        tuple(_p("trend", [f"{k}{n}" for n in COUNTS]) for k in ("IF", "IV", "OF", "OV")),
    ),
]

_USER: list[Claim] = []


def register(claim: Claim) -> Claim:
    """Add a claim to every later report (after the paper's); returns it."""
    if any(c.id == claim.id for c in (*CLAIMS, *_USER)):
        raise ValueError(f"claim {claim.id!r} exists already")
    _USER.append(claim)
    return claim


def unregister(claim_id: str) -> None:
    _USER[:] = [c for c in _USER if c.id != claim_id]


def registered() -> list[Claim]:
    return [*CLAIMS, *_USER]


def claim_from_dict(d: dict[str, Any]) -> Claim:
    """A claim from a JSON entry: {"id", "statement", "parts": [{"rule", "a", "b"?, "group"?}]}."""
    if not isinstance(d, dict) or not {"id", "statement", "parts"} <= set(d):
        raise ValueError('a claim needs "id", "statement" and "parts"')
    parts = []
    for p in d["parts"]:
        if not isinstance(p, dict) or "rule" not in p or "a" not in p:
            raise ValueError(f'claim {d["id"]}: a part needs "rule" and "a"')
        parts.append(_p(str(p["rule"]), p["a"], p.get("b", ()), str(p.get("group", "all"))))
    if not parts:
        raise ValueError(f"claim {d['id']}: no parts")
    return Claim(str(d["id"]), str(d["statement"]), tuple(parts))


def load_claims(path: Path) -> list[Claim]:
    """The claims of a JSON file (a list of claim entries); ValueError with the reason if it is not one."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a readable JSON claims file ({type(e).__name__}: {e})") from e
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a list of claims")
    try:
        return [claim_from_dict(d) for d in data]
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: {e}") from e


# -- evaluation ------------------------------------------------------------------------------


def evaluate(study: Study, claims: Sequence[Claim] | None = None, level: float = SUCCESS_MIN) -> list[ClaimResult]:
    """Every claim's parts at the convergence `level`, with Holm's correction over all tested parts."""
    claims = registered() if claims is None else claims
    results = [ClaimResult(c.id, c.statement, [RULES[s.rule].decide(study, s, level) for s in c.parts], c.parts)
               for c in claims]  # fmt: skip
    parts = [p for r in results for p in r.parts]
    raw = [p.p for p in parts]
    for p, q_bh, q_holm in zip(parts, stats.bh(raw), stats.holm(raw)):
        p.p_bh, p.p_holm = float(q_bh), float(q_holm)
        decided = p.outcome in (HOLDS, CONTRADICTED) and p.tested
        p.corrected = UNDECIDED if decided and not q_bh < stats.ALPHA else p.outcome
        p.holm = UNDECIDED if decided and not q_holm < stats.ALPHA else p.outcome
    return results


def rule_text(claims: Sequence[Claim]) -> str:
    """The verdict rule's words for the rules these claims use, in RULES' order."""
    used = {s.rule for c in claims for s in c.parts}
    return "\n".join(f"- {RULES[name].text}" for name in RULES if name in used)


def part(study: Study, rule: str, a: Sequence[str] | str, b: Sequence[str] | str = (), group: str = "all",
         level: float = SUCCESS_MIN) -> Part:  # fmt: skip
    """One part decided on its own (uncorrected): `part(study, "converges", "OF15", group="perturbed")`."""
    spec = _p(rule, a, b, group)
    return RULES[rule].decide(study, spec, level)
