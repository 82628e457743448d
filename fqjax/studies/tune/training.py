"""Training a batch of configurations (:func:`evaluate_batch`): built as a sweep's
(the configurations that share static structure in one compiled program), their
``seeds`` learners in one ``fqjax.train`` per ``chunk`` learners, each configuration
reporting its per-block value to its Optuna trials; a run whose configurations are
all pruned stops there."""
from __future__ import annotations

from fqjax.population.evaluate import evaluate
from fqjax.population.layout import CHUNK_PER_DEVICE
from fqjax.population.train import train
from fqjax.studies import sweeps
from fqjax.studies.tune.spec import BLOCK_TERM, Tune, objective_value, sweep_text


class _AllPruned(Exception):
    """Every configuration of a run was pruned after ``block``: the run stops."""

    def __init__(self, block):
        """``block``: the 0-based block after which the last configuration was pruned."""
        self.block = block


def _reporter(spec: Tune, config, run, rows, trials_of, pruning: bool):
    """(callback for train, curves, pruned): after each block, every configuration of
    the run reports its per-block value to its Optuna trials; a configuration the
    pruner stops is marked, and once every one is, the run stops (``_AllPruned``)."""
    curve, pruned = {cid: [] for cid in run}, {}

    def block_done(block, bo):
        """``train``'s callback after block ``block`` (its outputs ``bo``)."""
        for cid in run:
            if cid in pruned:
                continue
            terms = {"payoff": float(bo.payoff[rows[cid]].mean()),
                     "success": float(bo.success[rows[cid]].mean())}
            v = float(sum(w * terms[BLOCK_TERM[k]] for k, w in spec.objective.items()))
            curve[cid].append(v)
            if pruning:
                for trial in trials_of[cid]:
                    trial.report(v, block)
                if any(trial.should_prune() for trial in trials_of[cid]):
                    pruned[cid] = block
        if len(pruned) == len(run) and block < config.blocks - 1:
            raise _AllPruned(block)
    return block_done, curve, pruned


def _run(spec: Tune, sw, config, run, trials_of, pruning: bool, trainer_chunk, pad) -> dict:
    """One population run of the configurations ``run`` (config ids of ``sw``) x the
    seeds; returns {config id: result}."""
    learners = [(cid, s) for cid in run for s in range(spec.seeds)]
    rows = {cid: slice(j * spec.seeds, (j + 1) * spec.seeds) for j, cid in enumerate(run)}
    block_done, curve, pruned = _reporter(spec, config, run, rows, trials_of, pruning)
    try:
        r = train(spec.seed, config, sweeps.stack_params(sw, learners), len(learners),
                  env=sw.env, learner_ids=[s for _, s in learners],
                  chunk_size=trainer_chunk, pad_to=pad, callback=block_done)
    except _AllPruned as stop:
        r, blocks_run = None, stop.block + 1
    else:
        blocks_run = config.blocks
        _, suc = evaluate(r, chunk_size=trainer_chunk)
        both = suc.all(axis=1)
        pay, sr = r.block_mean("payoff")[:, -1], r.block_mean("success")[:, -1]
    out = {}
    for cid in run:
        res = {"blocks_run": blocks_run}
        if cid in pruned:
            res["pruned_at"] = pruned[cid] + 1
            res["curve"] = curve[cid]
        else:
            seeds_of = rows[cid]
            terms = {"test_all": float(both[seeds_of].mean()),
                     "final_payoff": float(pay[seeds_of].mean()),
                     "final_success": float(sr[seeds_of].mean())}
            res.update(terms, curve=curve[cid], value=objective_value(spec, terms))
        out[cid] = res
    return out


def evaluate_batch(spec: Tune, entries, pruning: bool):
    """Trains the configurations of ``entries`` ([(optuna.Trial, k, point)]);
    returns {k: result}: the per-block values, blocks run and, unless pruned (then
    ``pruned_at``, a block number), the final metrics and the objective ``value``."""
    import jax

    points = []
    for _, _, p in entries:
        if p not in points:
            points.append(p)
    sw = sweeps.parse(sweep_text(spec, spec.name, spec.seeds, spec.seed, points),
                      f"{spec.path}: batch")
    trials_of = {cid: [t for t, _, p in entries if p == points[cid]] for cid in range(len(points))}
    groups = {}
    for cid, _, config, _ in sw.configs:
        groups.setdefault(config, []).append(cid)
    trainer_chunk = min(spec.chunk, CHUNK_PER_DEVICE * len(jax.local_devices()))
    per_run = max(1, spec.chunk // spec.seeds)
    # Every run padded to the largest one's size: one compiled program per structure.
    pad = min(trainer_chunk, min(per_run, spec.batch) * spec.seeds)
    out = {}
    for config, cids in groups.items():
        for i in range(0, len(cids), per_run):
            out.update(_run(spec, sw, config, cids[i:i + per_run], trials_of, pruning,
                            trainer_chunk, pad))
    return {k: out[points.index(p)] for _, k, p in entries}
