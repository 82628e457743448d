"""Learned rules people can read: rule tables, population summaries, the fuzzylite export.

NumPy only (no JAX), so it also works on the output of ``fqjax.portable.deploy.load``.
"""
from __future__ import annotations

import io as _io
import re

import numpy as np

from fqjax.portable import deploy


def _score(fcs: deploy.FCS):
    """Each individual's selection score in the FCS's own selection mode (``xcs``:
    fitness x shifted q with the learner's own ``xcs_eps``, as ``fqjax.core.ga``)."""
    selection = fcs.config.get("selection", "paper")
    if selection in ("egreedy", "optimistic"):
        return fcs.q
    if selection == "xcs":
        eps = np.float32((fcs.params or {}).get("xcs_eps", 0.01))
        return fcs.fitness * (fcs.q - fcs.q.min(axis=1, keepdims=True) + eps)
    return fcs.fitness


def rule_table(fcs: deploy.FCS, sort: str | None = None):
    """One row per rule: the IF part, the winner, its q, Delta q, fitness, how often
    the rule fired, and the runner-up (second best by the selection mode's score).

    ``sort``: None (rule order) or a column (``fitness``, ``q``, ``dq``, ``fired``),
    descending.
    """
    sizes = [len(c) for c in fcs.centers]
    labels = fcs.labels
    score = _score(fcs)
    rows = []
    for m in range(fcs.num_rules):
        idx, rest = [], m
        for n in reversed(sizes):
            idx.append(rest % n)
            rest //= n
        idx = idx[::-1]
        cond = " AND ".join(f"{name} is {labels[i][j]}"
                            for i, (name, j) in enumerate(zip(fcs.inputs, idx)))
        w = int(fcs.winners[m])
        others = [k for k in np.argsort(-score[m], kind="stable") if k != w]
        rows.append({"rule": m, "if": cond, "then": fcs.commands[w],
                     "q": float(fcs.q[m, w]), "dq": float(fcs.dq[m, w]),
                     "fitness": float(fcs.fitness[m, w]), "fired": int(fcs.fired[m]),
                     "runner_up": fcs.commands[int(others[0])] if others else ""})
    if sort is not None:
        if sort not in ("fitness", "q", "dq", "fired", "rule"):
            raise ValueError(f"sort must be one of fitness, q, dq, fired, rule; got {sort!r}")
        rows.sort(key=lambda r: -r[sort] if sort != "rule" else r[sort])
    return rows


def format_table(rows, fmt: str = "text") -> str:
    """Rows of :func:`rule_table` as ``text`` (IF ... THEN ...), ``md`` or ``csv``."""
    cols = ["rule", "if", "then", "q", "dq", "fitness", "fired", "runner_up"]
    cell = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    if fmt == "csv":
        out = _io.StringIO()
        out.write(",".join(cols) + "\n")
        for r in rows:
            out.write(",".join(f'"{r[c]}"' if c == "if" else cell(r[c]) for c in cols) + "\n")
        return out.getvalue()
    if fmt == "md":
        lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(cell(r[c]) for c in cols) + " |" for r in rows]
        return "\n".join(lines) + "\n"
    if fmt != "text":
        raise ValueError(f"format must be text, md or csv; got {fmt!r}")
    return "".join(f"{r['rule']:2d}: IF {r['if']} THEN {r['then']}   (q {r['q']:+.4f}, "
                   f"dq {r['dq']:+.2e}, fitness {r['fitness']:.3f}, fired {r['fired']}, "
                   f"runner-up {r['runner_up']})\n" for r in rows)


def population_summary(best_fcs, num_actions: int | None = None):
    """``i32[rules, actions]``: how many learners' best FCS picks each command per rule
    (``num_actions`` default: chase-ball's 6, or more if a winner needs it)."""
    best_fcs = np.asarray(best_fcs)
    k = num_actions or max(len(deploy.COMMANDS), int(best_fcs.max(initial=0)) + 1)
    return np.stack([np.bincount(best_fcs[:, m], minlength=k) for m in range(best_fcs.shape[1])])


def to_fll(fcs: deploy.FCS, name: str = "fqjax_fcs") -> str:
    """The FCS in the fuzzylite language (FLL), for pyfuzzylite / fuzzylite.

    Inputs keep our partitions (``lock-range`` clamps inputs to the outer centres,
    which is our shoulders). A ``vote`` FCS: one output variable per command, a
    zero-order Takagi-Sugeno system (``Constant 1`` consequents, ``WeightedSum``), so
    each output is the summed strength of the rules whose winner is that command and
    the argmax of the outputs (ties to the first) is our fuzzy vote. A ``blend`` FCS
    over continuous actions (``config["actions"]``): one output variable per action
    dimension, a zero-order Takagi-Sugeno system with one ``Constant`` term per
    command (its point's value) and the ``WeightedAverage`` defuzzifier, so each
    output is ``sum_m delta_m a_{w_m} / sum_m delta_m``, our blend (docs/design.md,
    "Continuous actions"). Supports the ``triangle`` and ``trapezoid`` shapes.
    """
    if fcs.membership not in ("triangle", "trapezoid"):
        raise ValueError(f"FLL export supports triangle and trapezoid sets, not {fcs.membership!r}")
    blend = fcs.inference == "blend" and fcs.actions is not None
    if fcs.inference != "vote" and not blend:
        raise ValueError(f"FLL export supports inference='vote', and 'blend' over continuous "
                         f"actions, not {fcs.inference!r}")
    ident = _fll_names(fcs, commands=not blend)
    kind = "blend of the winners' actions" if blend else "fuzzy vote"
    lines = [f"Engine: {name}",
             f"description: exported by fqjax: ABFQL fuzzy classifier system ({kind})"]
    lines += _fll_inputs(fcs, ident)
    if blend:
        outputs = _fll_blend_outputs(fcs)
        for block in outputs.values():
            lines += block
        then = [" and ".join(f"{var} is c{int(w)}" for var in outputs) for w in fcs.winners]
    else:
        outputs = [ident[cmd] for cmd in fcs.commands]
        for var in outputs:
            lines += [f"OutputVariable: {var}", "  enabled: true", "  range: 0.000 1.000",
                      "  lock-range: false", "  aggregation: none",
                      "  defuzzifier: WeightedSum TakagiSugeno", "  default: 0.000",
                      "  lock-previous: false", "  term: yes Constant 1.000"]
        then = [f"{ident[fcs.commands[int(w)]]} is yes" for w in fcs.winners]
    conj = "AlgebraicProduct" if fcs.tnorm == "product" else "Minimum"
    lines += ["RuleBlock: rules", "  enabled: true", f"  conjunction: {conj}",
              "  disjunction: none", "  implication: none", "  activation: General"]
    for m, cond in enumerate(_fll_conditions(fcs, ident)):
        lines.append(f"  rule: if {cond} then {then[m]}")
    return "\n".join(lines) + "\n"


def _num(v) -> str:
    return f"{float(v):.9g}"


def _fll_inputs(fcs: deploy.FCS, ident: dict) -> list[str]:
    """The FLL input variables: our partitions as Ramp / Triangle / Trapezoid terms."""
    p = fcs.plateau if fcs.membership == "trapezoid" else 0.0
    lines = []
    for i, (var, c) in enumerate(zip(fcs.inputs, fcs.centers)):
        labels = [ident[x] for x in fcs.labels[i]]
        lines += [f"InputVariable: {ident[var]}", "  enabled: true",
                  f"  range: {_num(c[0])} {_num(c[-1])}", "  lock-range: true"]
        for j, label in enumerate(labels):
            if j > 0:
                a, b = c[j - 1] + p * (c[j] - c[j - 1]), c[j] - p * (c[j] - c[j - 1])
            if j < len(c) - 1:
                cc, d = c[j] + p * (c[j + 1] - c[j]), c[j + 1] - p * (c[j + 1] - c[j])
            if j == 0:
                term = f"Ramp {_num(d)} {_num(cc)}"
            elif j == len(c) - 1:
                term = f"Ramp {_num(a)} {_num(b)}"
            elif p == 0.0:
                term = f"Triangle {_num(a)} {_num(c[j])} {_num(d)}"
            else:
                term = f"Trapezoid {_num(a)} {_num(b)} {_num(cc)} {_num(d)}"
            lines.append(f"  term: {label} {term}")
    return lines


def _fll_blend_outputs(fcs: deploy.FCS) -> dict:
    """{output variable: its FLL lines}: one per action dimension, a Constant term
    ``c{k}`` per command k (its point's value), WeightedAverage."""
    points = fcs.actions
    names = fcs.action_names or [f"action_{i}" for i in range(points.shape[1])]
    out = {}
    for i, var in enumerate(re.sub(r"\W", "_", n) for n in names):
        lo, hi = float(points[:, i].min()), float(points[:, i].max())
        out[var] = [f"OutputVariable: {var}", "  enabled: true",
                    f"  range: {_num(lo)} {_num(hi)}", "  lock-range: false",
                    "  aggregation: none", "  defuzzifier: WeightedAverage TakagiSugeno",
                    "  default: nan", "  lock-previous: false",
                    *(f"  term: c{k} Constant {_num(v)}" for k, v in enumerate(points[:, i]))]
    return out


def _fll_conditions(fcs: deploy.FCS, ident: dict) -> list[str]:
    """Each rule's antecedent (the grid, row-major over the inputs)."""
    sizes = [len(c) for c in fcs.centers]
    out = []
    for m in range(fcs.num_rules):
        idx, rest = [], m
        for n in reversed(sizes):
            idx.append(rest % n)
            rest //= n
        out.append(" and ".join(f"{ident[name]} is {ident[fcs.labels[i][j]]}"
                                for i, (name, j) in enumerate(zip(fcs.inputs, idx[::-1]))))
    return out


def _fll_names(fcs: deploy.FCS, commands: bool = True) -> dict:
    """FLL identifiers (letters, digits, _) for the FCS's input, label and (with
    ``commands``) command names; refuses names that would collide once made
    identifiers."""
    out = {}
    names = [*fcs.inputs, *(x for lab in fcs.labels for x in lab)]
    for name in names + (list(fcs.commands) if commands else []):
        ident = re.sub(r"\W", "_", name)
        if not re.match(r"[A-Za-z_]", ident):
            ident = "_" + ident
        out[name] = ident
    for group in (fcs.inputs, fcs.commands) if commands else (fcs.inputs,):
        idents = [out[n] for n in group]
        if len(set(idents)) != len(idents):
            raise ValueError(f"FLL export: names {group} collide as identifiers {idents}")
    return out
