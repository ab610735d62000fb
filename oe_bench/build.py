"""oe-bench build: CALVIN's evaluation chains rendered in every subset, with base or hard assets."""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

from oe_bench import goals, suite
from oe_bench.build_config import BuildConfig
from oe_bench.demos import FALLBACKS
from oe_bench.goal_images import GOAL_FALLBACKS
from oe_bench.kit import OBJECT_FALLBACKS, Kit, prepare
from oe_bench.rows import build_sequence
from oe_bench.sequences import NUM_SEQUENCES, EvalSequence, eval_sequences
from oe_bench.sim_render import AZIMUTH_DEG, DISTANCE_SCALE, ELEVATION_DEG
from oe_bench.suite import SuiteSequence
from oe_data import __version__, outdir
from oe_data.errors import ConfigError, SourceError
from oe_data.executors import Given, check_options, make_executor
from oe_data.sources.calvin import CalvinSplit, open_calvin

Progress = Callable[[str, str, int, int], None]


# -- plan ---------------------------------------------------------------------------------------------


def assign(sequences: list[EvalSequence], subsets: tuple[str, ...], disjoint: bool) -> dict[str, list[EvalSequence]]:
    """Which chains each subset renders: all of them (paired), or dealt round-robin (disjoint)."""
    if not disjoint:
        return {t: list(sequences) for t in subsets}
    return {t: [s for s in sequences if s.index % len(subsets) == k] for k, t in enumerate(subsets)}


@dataclass
class _Ledger:
    """What the manifest summarises, gathered from the finished rows' provenance (in the driver only)."""

    fallbacks: list[dict] = field(default_factory=list)
    tally: dict[str, Counter] = field(default_factory=dict)
    approximate: Counter = field(default_factory=Counter)  # subset -> goals that need not show the chain's state

    def count(self, what: str, value: str) -> None:
        self.tally.setdefault(what, Counter())[value] += 1

    def add(self, seq: SuiteSequence) -> None:
        for position, sub in enumerate(seq.subtasks):
            self._note(seq.subset, seq.sequence_id, position, sub.task, sub.provenance)

    def _note(self, subset: str, sequence_id: int, position: int, task: str, record: dict) -> None:
        where = {"type": subset, "sequence_id": sequence_id, "position": position, "task": task}
        if record.get("fallback"):
            self.fallbacks.append({**where, "fallback": record["fallback"]})
        for obj in record.get("objects", []):
            if obj.get("fallback"):
                self.fallbacks.append({**where, "object": obj["object"], "fallback": obj["fallback"]})
            self.count("vos_sources", obj.get("scene") or obj.get("source") or obj.get("fallback", "?"))
        if subset == "oif":
            self.count("oif_fonts", record["font"])
            self.count("oif_backgrounds", record["background"])
            hand = "font" if record["handwriting_font"] else "effect" if record["handwriting_effect"] else "none"
            self.count("oif_handwriting", hand)
        if "view" in record:
            self.count(f"{subset}_views", record["view"]["kind"])
        if "scene" in record and subset in ("vgr", "vdl"):
            self.count(f"{subset}_scenes", record["scene"])
        if "replay_solved" in record:
            self.count(f"{subset}_replays", "solved" if record["replay_solved"] else "not solved")
        goal = record.get("goal")
        if goal is not None:
            self.count(f"{subset}_goals", goal["method"] + ("/" + goal["placement"] if "placement" in goal else ""))
            if goal.get("approximate"):
                self.approximate[subset] += 1


# -- the build ----------------------------------------------------------------------------------------


def _open_source(src: Path) -> dict[str, CalvinSplit]:
    splits = open_calvin(src)
    if "validation" not in splits:
        found = ", ".join(sorted(splits)) or "none"
        raise SourceError(
            f"has no validation/ split (the evaluation environment, scene D; found {found}); "
            "pass the dataset root that holds validation/ (and training/ for the hard level)",
            src,
        )
    return splits


def source_identity(src: Path, splits: dict[str, CalvinSplit]) -> dict:
    digest = hashlib.sha256()
    for name in sorted(splits):
        digest.update(name.encode())
        digest.update(splits[name].fingerprint.encode())
    return {
        "kind": "calvin",
        "path": str(Path(src).resolve()),
        "fingerprint": digest.hexdigest(),
        "splits": {n: {"fingerprint": s.fingerprint, "frames": s.num_frames, "windows": len(s.windows),
                       "scenes": s.scenes} for n, s in sorted(splits.items())},
    }


CHUNK = 8  # sequences per worker task


def _build_chunk(kit: Kit, job: tuple[str, list[EvalSequence]]) -> list[SuiteSequence]:
    subset, chains = job
    return [build_sequence(kit, seq, subset) for seq in chains]


def _rows(kit: Kit, plan: dict[str, list[EvalSequence]], workers: int) -> Iterator[SuiteSequence]:
    """Every row, subset by subset in plan order; the same rows whatever `workers` (each subtask has its own seed)."""
    jobs = [(t, chains[i:i + CHUNK]) for t, chains in plan.items() for i in range(0, len(chains), CHUNK)]
    # Forked workers start from the driver's prepared kit, its simulator included: a simulator rebuilt in a fresh
    # process renders other bytes than the one prepare() has used. Rows come back in job order.
    with make_executor("local", workers, state=Given(kit), start="fork") as executor:
        for rows in executor.map(_build_chunk, jobs):
            yield from rows


def build_suite(src: str | Path, out: str | Path, config: BuildConfig = BuildConfig(),
                progress: Progress | None = None, overwrite: bool = False, workers: int = 1) -> dict:
    """Build a suite folder from a CALVIN dataset root; returns the manifest (written last, atomically).

    `workers` > 1 renders rows in that many processes; the output bytes do not depend on it.
    """
    src, out = Path(src), Path(out)
    check_options("local", workers)
    # The output-folder rules (kind, lock, only our own files removed) live in oe_data/outdir.py.
    with outdir.claim(out, suite.KIND, "suite", lock=False) as claim:
        if claim.state == "complete" and not overwrite:
            raise ConfigError("output folder already holds a suite; pass --overwrite to replace it", out)
        return _build(src, out, claim, config, progress, workers)


def _build(src: Path, out: Path, claim: outdir.Claim, config: BuildConfig, progress: Progress | None,
           workers: int) -> dict:
    splits = _open_source(src)
    sequences = eval_sequences(NUM_SEQUENCES)[: config.num_sequences]
    plan = assign(sequences, config.subsets, config.disjoint)
    kit = prepare(src, splits, config, plan, progress)
    try:
        return _write(src, out, claim, config, splits, plan, kit, progress, workers)
    finally:
        if kit.sim is not None:
            kit.sim.close()  # this process's calvin_env clients go: a later env here is built as in a fresh one


def _write(src: Path, out: Path, claim: outdir.Claim, config: BuildConfig, splits: dict[str, CalvinSplit],
           plan: dict[str, list[EvalSequence]], kit: Kit, progress: Progress | None, workers: int) -> dict:
    claim.start({"seed": config.seed, "level": config.level}, remove=outdir.listed_files(claim.manifest))

    ledger = _Ledger()
    rows = _rows(kit, plan, workers)
    files, counts = [], {}
    try:
        for subset, chains in plan.items():
            tasks: Counter = Counter()

            def take(subset=subset, chains=chains, tasks=tasks):
                for _ in chains:
                    row = next(rows)
                    tasks.update(row.tasks)
                    ledger.add(row)
                    if progress is not None:
                        progress("frames", subset, 1, len(chains))
                    yield row

            files.append({"type": subset, **suite.write_sequences(out, subset, take())})
            counts[subset] = {"sequences": len(chains), "tasks": dict(sorted(tasks.items()))}
            if progress is not None:
                progress("done", subset, len(chains), len(chains))
    finally:
        rows.close()  # shuts the worker pool down at once, also when a row or a write fails

    manifest = _manifest(src, splits, config, kit, ledger, plan, files, counts)
    suite.write_manifest(out, manifest)
    claim.commit()
    return manifest


def _manifest(src, splits, config: BuildConfig, kit: Kit, ledger: _Ledger, plan, files, counts) -> dict:
    level = kit.level
    demo_assets = {
        task: {"windows": [d.key for d in r.demos], "scenes": sorted({d.scene for d in r.demos}),
               **({"fallback": r.fallback} if r.fallback else {})}
        for task, r in sorted(kit.demos.items())
    }
    objects = {}
    if kit.pool is not None:
        objects = kit.pool.summary()
        fallback_summary = kit.fallback_pool.summary() if kit.fallback_pool is not None else {}
        for obj, how in sorted(kit.object_fallback.items()):
            entry = fallback_summary.get(obj, {"count": 0, "items": []}) if how == "other-scene" else {}
            objects[obj] = {**entry, "fallback": how}
    return {
        "kind": suite.KIND,
        "format_version": suite.FORMAT_VERSION,
        "tool": {"name": "oe-vla", "version": __version__},
        "level": config.level,
        "seed": config.seed,
        "config": config.to_dict(),
        "level_spec": asdict(level),
        "source": source_identity(src, splits),
        "protocol": {
            "sequences": f"CALVIN get_sequences({NUM_SEQUENCES}), the first {config.num_sequences}",
            "assignment": "disjoint (round-robin by sequence_id)" if config.disjoint else "paired (every type renders every chain)",
            "initial_state": "get_env_state_for_initial_condition: robot_obs / scene_obs for scene D",
            "steps_per_subtask": 360,
            "source_text": "CALVIN's evaluation sentence of the task (new_playtable_validation.yaml [0])",
        },
        "types": list(plan),
        "files": files,
        "counts": counts,
        "assets": {
            "objects": objects,
            "demos": demo_assets,
            "object_crops_dropped": dict(sorted(kit.filtered.items())),
            "tallies": {k: dict(sorted(v.items())) for k, v in sorted(ledger.tally.items())},
            "approximate_goals": dict(sorted(ledger.approximate.items())),
            "oif_styles": kit.renderer.describe() if kit.renderer is not None else None,
        },
        "fallbacks": ledger.fallbacks,
        **({"no_simulator": kit.no_sim} if kit.no_sim else {}),  # why goals and demos come without calvin_env
        "fallback_rules": {"demos": FALLBACKS, "objects": OBJECT_FALLBACKS, "goals": GOAL_FALLBACKS},
        "conventions": {
            "instruction": "segments of text or inline image bytes (frame is always null): a suite needs no dataset",
            "goal_state": "VGR: the chain's state after the subtask, composed from the state before it (articulated "
                          "objects at their post-task values; blocks and robot from the end of a real demo, placed by "
                          "goals.PLACEMENTS) and rendered in calvin_env; goal_robot_obs/goal_scene_obs hold it "
                          "(scene D terms); hard renders it in the chain's scene with its fixtures",
            "goal_placements": goals.PLACEMENTS,
            "camera_moves": {"azimuth_deg": AZIMUTH_DEG, "elevation_deg": ELEVATION_DEG,
                             "distance_scale": DISTANCE_SCALE, "about": "orbit of the static camera about its "
                             "look-at point, each drawn uniformly with a random sign (hard only; per image)"},
            "demo_frames": f"VDL: {config.vdl_frames} frames uniform over the window, first and last included",
            "no_flip": "no image is ever mirrored: many tasks name left and right",
        },
    }

