"""`aa bench`: the paper's table over a suite of real assets, next to the PyBullet bound.

The bound is measured in the same run, on the same machine: the raw
``stepSimulation`` rate of a skill's validation world holding its reference
object (the mug, for the parallel-jaw skills), times the validator count,
divided by the physics steps the run's candidates took on average (failing
trials stop early, settled holds end early). That is how
many candidates per second the validators could simulate if they did nothing
but step physics. Our throughput is candidates simulated per second of batch
wall clock (grounding, generation, collision checks and recording included).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from typing import Optional

import numpy as np
import pybullet_data

# Everyday objects of pybullet_data that are object-sized as shipped (the
# bunny, soccer ball and torus are modelled at 1-2 m and are left out).
EVERYDAY = ("objects/mug.urdf", "duck_vhacd.urdf", "teddy_vhacd.urdf", "cube_small.urdf",
            "sphere_small.urdf", "lego/lego.urdf", "jenga/jenga.urdf", "domino/domino.urdf")

# Paper, rollout collection (Data Succ. %, Traj./h, Att./Succ.) with annotations and without.
PAPER_ROLLOUTS = {"bank": (90.5, 300, 1.11), "baseline": (29.0, 70, 3.45)}


# robosuite's household meshes, as `make setup` fetches them (tools/fetch_assets.py)
HOUSEHOLD = ("bottle", "bread", "can", "cereal", "lemon", "milk")


# Large enough for two hands: the bounding box's longest side at least this, its middle side at
# least LARGE_MIDDLE (m). Two Allegro palms side by side span about 0.2 m; the pairing wants the
# wrists 0.10 m apart.
LARGE_LONGEST, LARGE_MIDDLE = 0.15, 0.08


def two_hand_sized(path: str) -> bool:
    """Whether the asset at ``path`` is large enough for two hands (LARGE_LONGEST, LARGE_MIDDLE)."""
    from aa_core.assets.loading import load_asset

    parts = load_asset(str(path)).collision_parts
    v = np.concatenate([np.asarray(p.vertices, dtype=float) for p in parts])
    side = np.sort(np.ptp(v, axis=0))
    return bool(side[2] >= LARGE_LONGEST and side[1] >= LARGE_MIDDLE)


def large_random_urdfs(count: int, scan: int = 1000) -> list:
    """The first ``count`` random_urdfs (of the first ``scan``) large enough for two hands."""
    from aa_core.errors import AnnotateError

    data = pathlib.Path(pybullet_data.getDataPath()) / "random_urdfs"
    out = []
    for i in range(scan):
        if len(out) >= count:
            break
        path = data / f"{i:03d}" / f"{i:03d}.urdf"
        try:
            if two_hand_sized(str(path)):
                out.append(str(path))
        except (AnnotateError, OSError):
            continue   # the suite's known bad inputs (NaN vertices) are not large objects
    return out


def large_ready(pairs, assets) -> tuple:
    """Per two-handed skill, (ready, pairs) over the assets large enough for two hands; the line that says so."""
    from aa_core import skills
    from aa_core.banks.metrics import skill_rows
    from aa_core.errors import AnnotateError

    def sized(path):
        try:
            return two_hand_sized(path)
        except (AnnotateError, OSError):
            return False

    large = {a for a in assets if sized(a)}
    two = {name for name, skill in skills.REGISTRY.items() if skill.end_effectors == 2}
    rows = skill_rows([p for p in pairs if p.asset in large and p.skill in two])
    figures = {k: (r.ready_pairs, r.pairs) for k, r in rows.items()}
    if not figures:
        return figures, []
    return figures, [f"Ready on the {len(large)} assets large enough for two hands (longest side >= "
                     f"{LARGE_LONGEST} m, middle side >= {LARGE_MIDDLE} m): " + ", ".join(
                         f"{k} {100 * a / b:.1f}% ({a} of {b})" for k, (a, b) in figures.items())]


def articulated_suite(seeds: int, folder: pathlib.Path) -> list:
    """scene-synthesizer's articulated kinds at seeds 0..seeds-1, exported to URDF under ``folder``."""
    from aa_core.assets.procedural import KINDS, export
    from aa_core.export.episodes import stdout_to_stderr

    with stdout_to_stderr():   # scene-synthesizer prints while it builds
        return [str(export(kind, seed, folder).resolve()) for seed in range(seeds) for kind in KINDS]


def pair_suite(skill: str, seeds: int, folder: pathlib.Path) -> list:
    """(active, passive) URDF pairs of a pairwise skill's suite at seeds 0..seeds-1, written under ``folder``."""
    from aa_core.assets import pairwise_kinds
    from aa_core.assets.prismatic import shape_sorter

    if skill == "insertion":
        sorter = shape_sorter(folder / "shape_sorter")
        nuts = [pairwise_kinds.robosuite_nut_peg(shape, folder) for shape in pairwise_kinds.NUT_PEG]
        return ([(str(peg), str(hole)) for peg, hole, _ in pairwise_kinds.insertion_suite(range(seeds), folder)]
                + [(str(sorter.parent / f"{peg}.urdf"), str(sorter)) for peg in ("cube", "prism", "cylinder")]
                + [(str(n.nut_urdf), str(n.peg_urdf)) for n in nuts])
    if skill == "hanging":
        return [(str(loop), str(support)) for loop, support, _ in pairwise_kinds.hanging_suite(range(seeds), folder)]
    return []


def scene_suite(seeds: int, folder: pathlib.Path) -> list:
    """Scene URDFs of navigation's suite at seeds 0..seeds-1 (:mod:`aa_core.assets.scenes`), written under
    ``folder``."""
    from aa_core.assets.scenes import LAYOUTS, room_scene, two_rooms
    from aa_core.export.episodes import stdout_to_stderr

    with stdout_to_stderr():   # scene-synthesizer prints while it builds
        return [str(pathlib.Path(t.urdf).resolve()) for seed in range(seeds)
                for t in [room_scene(layout, seed, folder) for layout in LAYOUTS] + [two_rooms(seed, folder)]]


def part_ready(reports, skill_names) -> tuple:
    """Per skill acting on movable parts: (ready parts, parts, median clusters per ready part), and its line.

    A failed request counts its asset's movable joints as attempted parts none of which is ready.
    """
    from aa_core.assets.loading import load_asset
    from aa_core.errors import AnnotateError

    out = {}
    for skill in skill_names:
        rows = [r["movable_parts"][skill] for r in reports if skill in r.get("movable_parts", {})]
        if not rows:
            continue
        failed = 0
        for r in reports:
            if not r["success"]:
                try:
                    failed += len(load_asset(r["asset"]).joints)
                except (AnnotateError, OSError):
                    failed += 1
        clusters = [c for row in rows for c in row["clusters"]]
        out[skill] = (sum(row["ready"] for row in rows), sum(row["parts"] for row in rows) + failed,
                      float(np.median(clusters)) if clusters else None)
    from aa_core import skills

    lines = [f"{skill} per ({'scene, target' if skills.get(skill).on_scenes else 'asset, movable part'}): Ready "
             f"{100 * a / b:.1f}% ({a} of {b}), median clusters per "
             f"ready part {'-' if c is None else f'{c:.0f}'}" for skill, (a, b, c) in out.items()]
    return out, lines


def suite(random_count: int, everyday: bool, household: bool = False, large: int = 0) -> list:
    data = pathlib.Path(pybullet_data.getDataPath())
    assets = [str(data / "random_urdfs" / f"{i:03d}" / f"{i:03d}.urdf") for i in range(random_count)]
    assets += [a for a in large_random_urdfs(large) if a not in assets]
    if everyday:
        assets += [str(data / rel) for rel in EVERYDAY if (data / rel).exists()]
    if household:
        from aa_core.embodiment import resolve_data_uri

        meshes = resolve_data_uri("aa_assets://robosuite/objects/meshes")
        assets += [str(meshes / f"{name}.obj") for name in HOUSEHOLD if (meshes / f"{name}.obj").exists()]
    return assets


def served_skills(embodiment: str) -> list:
    """The implemented skills ``embodiment`` serves, in registry order."""
    from aa_core import skills
    from aa_core.embodiment import load_embodiment

    emb_file = load_embodiment(embodiment)
    return [s for s in skills.implemented() if s in emb_file.skills]


def measure_bound(embodiment: str, skill_names, seconds: float = 3.0) -> Optional[dict]:
    """Raw steps/s of a validation world in the state a passing candidate leaves it, one core (None when no
    skill of the embodiment steps a simulation).

    The first of ``skill_names`` that can measure its world
    (:meth:`aa_core.skills.skill.Skill.step_rate`) does, else the first other
    skill of the embodiment that can; contact solving is part of every step
    measured.
    """
    from aa_core import skills
    from aa_core.embodiment import load_embodiment
    from aa_core.export.episodes import stdout_to_stderr

    emb_file = load_embodiment(embodiment)
    # then the embodiment's other skills: a one-hand world steps faster than a two-hand one, so its
    # rate over-states a two-hand bound, never under-states it
    others = [s for s in served_skills(embodiment) if s not in skill_names]
    for name in list(skill_names) + others:
        skill = skills.get(name)
        if name not in emb_file.skills:
            continue
        with stdout_to_stderr():   # the table goes to stdout; PyBullet's loaders print there too
            rate = skill.step_rate(skill.configure(emb_file), seconds)
        if rate is not None:
            return {"steps_per_second": rate, "skill": name}
    # navigation places its robot kinematically: no stepSimulation, so no step-rate bound
    return None


def cmd_bench(args) -> int:
    from aa_core import skills
    from aa_core.banks.metrics import format_rows, skill_rows, stopped_at

    from .session import BatchRunner, GraphSession

    assets = suite(args.random, not args.no_everyday, args.household, args.large)
    if args.articulated:
        assets += articulated_suite(args.articulated, pathlib.Path(args.out) / "articulated")
    if not args.skills:
        args.skills = served_skills(args.embodiment or "franka_panda")
    single = [s for s in args.skills if not skills.get(s).pairwise and not skills.get(s).on_scenes]
    # each pairwise skill runs its own suite as a batch of its own, so its Ann./min counts its own wall
    # clock (with the holding skill's grasps it needs) and none of another skill's; scene skills run on scenes
    batches = [(single, assets)] if single and assets else []
    on_scenes = [s for s in args.skills if skills.get(s).on_scenes]
    if on_scenes:
        if not args.scenes:
            sys.stderr.write(f"bench: {' '.join(on_scenes)} run on scenes: give --scenes SEEDS for the suite\n")
            return 2
        batches.append((on_scenes, scene_suite(args.scenes, pathlib.Path(args.out).resolve() / "scenes")))
    for name in [s for s in args.skills if skills.get(s).pairwise]:
        if not args.pairs:
            sys.stderr.write(f"bench: {name} is pairwise: give --pairs SEEDS for its suite\n")
            return 2
        batches.append(([name], pair_suite(name, args.pairs, pathlib.Path(args.out).resolve() / "pairs")))
    inputs = [item for _, items in batches for item in items]
    bound = measure_bound(args.embodiment or "franka_panda", args.skills)
    sys.stderr.write(f"bench: {len(inputs)} assets and pairs, skills {' '.join(args.skills)}, "
                     f"{args.validators} validators\n")
    reports, pairs, rows, wall = [], [], {}, 0.0
    with GraphSession(args, rollouts=args.rollouts > 0, inputs=inputs) as session:
        for names, items in batches:
            batch_args = argparse.Namespace(**{**vars(args), "skills": names})
            t0 = time.monotonic()
            batch_reports = BatchRunner(session, batch_args, items).run()
            batch_wall = time.monotonic() - t0
            wall += batch_wall
            batch_pairs = [p for r in batch_reports for p in r.pop("_pairs")]
            for name, row in skill_rows(batch_pairs, wall_seconds=batch_wall).items():
                # a pairwise batch also runs its holding skill: its grasps are a means, reported apart
                rows[name if name in names else f"{name} (holding, {names[0]})"] = row
            reports += batch_reports
            pairs += batch_pairs
        rollout_lines, rollout_json = (rollout_bench(session, args, reports) if args.rollouts > 0 else ([], {}))
    simulated = sum(p.ik_feasible for p in pairs)
    steps = sum(p.physics_steps for p in pairs)
    ours = simulated / wall
    steps_per_candidate = steps / simulated if simulated else float("nan")
    if bound is not None:
        bound["steps_per_candidate"] = steps_per_candidate
        bound_total = bound["steps_per_second"] * args.validators / steps_per_candidate
        bound["candidates_per_second"] = bound_total
        bound_lines = [
            f"PyBullet bound: {bound['steps_per_second']:.0f} steps/s ({bound['skill']} world holding its reference "
            f"object, one core, median of 3) x {args.validators} validators / {steps_per_candidate:.0f} steps per "
            f"simulated candidate (measured in this run) = {bound_total:.1f} candidates/s",
            f"ours: {simulated} candidates simulated in {wall:.0f} s = {ours:.1f}/s "
            f"= {100 * ours / bound_total:.0f}% of the bound"]
    else:
        bound_lines = ["PyBullet bound: none (no skill run steps a simulation: navigation places its robot "
                       "kinematically)", f"ours: {simulated} candidates simulated in {wall:.0f} s = {ours:.1f}/s"]
    failures = [(r["asset"], r["message"]) for r in reports if not r["success"]]
    lines = [
        f"suite: {len(assets)} assets ({args.random} random_urdfs"
        f"{' + everyday objects' if not args.no_everyday else ''}"
        f"{' + robosuite household meshes' if args.household else ''}"
        f"{f' + {args.large} random_urdfs large enough for two hands' if args.large else ''}"
        f"{f' + scene-synthesizer furniture at {args.articulated} seeds' if args.articulated else ''}"
        f"{f' + the pairwise suites at {args.pairs} seeds' if args.pairs else ''}"
        f"{f' + the scene suite at {args.scenes} seeds' if args.scenes else ''}), "
        f"wall clock {wall:.0f} s, "
        f"{args.validators} validators",
        format_rows(rows),
        "",
        "Pass = physics-validated / generated candidates, as the paper defines it; sim-pass (above) is "
        "over simulated candidates and has no paper column",
        f"{'skill':<9} {'Pass % (paper)':>15} {'Ready % (paper)':>16} {'Ann/min (paper)':>16} "
        f"{'Acc/Ready (paper)':>18} {'clusters (paper)':>17}",
    ]
    large, large_lines = large_ready(pairs, assets)
    parts, part_lines = part_ready(reports, args.skills)
    large_lines = large_lines + part_lines
    for skill, r in rows.items():
        if skill not in skills.REGISTRY:
            continue   # a holding skill's row: no paper column
        pp = skills.REGISTRY[skill].paper
        ref = (lambda x: f"({x:g})" if x is not None else "")
        clusters = f"{r.median_clusters:.0f}" if r.median_clusters is not None else "-"
        lines.append(
            f"{skill:<9} {100 * r.pass_rate:>6.1f} {ref(pp and pp.pass_rate):>8} {100 * r.ready_rate:>7.1f} "
            f"{ref(pp and pp.ready_rate):>8} {r.ann_per_min:>7.0f} {ref(pp and pp.ann_per_min):>8} "
            f"{r.accept_per_ready:>9.0f} {ref(pp and pp.accept_per_ready):>8} "
            f"{clusters:>8} {ref(pp and pp.clusters):>8}")
    lines += large_lines + [""] + bound_lines + [f"failed assets: {len(failures)}"] + [
        f"  {a}: {m}" for a, m in failures]
    empty = [(p.asset, p.skill, stopped_at(p)) for p in pairs if stopped_at(p)]
    lines += [f"assets with nothing retained: {len(empty)} (where the funnel emptied)"]
    lines += [f"  {pathlib.Path(a).name} {s}: {where}" for a, s, where in empty] + rollout_lines
    print("\n".join(lines))
    if args.json_out:
        pathlib.Path(args.json_out).write_text(json.dumps(
            {"assets": len(assets), "wall_time": wall, "bound": bound, "throughput": ours,
             "skills": {k: v.__dict__ for k, v in rows.items()}, "failures": failures,
             "two_hand_sized_ready": large, "movable_part_ready": parts,
             "rollouts": rollout_json, "reports": reports}, indent=1, default=str))
    return 0


def rollout_bench(session, args, reports) -> tuple:
    """Collect ``args.rollouts`` episodes per policy on every annotated asset's bag; the table lines.

    Both policies run on the same scenes (same seeds) in the same graph, one
    asset after the other. The figures are recomputed from the rollouts in
    the rollout bags (:func:`aa_core.rollout.metrics.collection_metrics`),
    each policy over its own summed collection wall clock.
    """
    from aa_core.rollout.metrics import collection_metrics
    from aa_interfaces.action import CollectRollouts
    from aa_ros import qos
    from aa_ros.bag import read_messages
    from aa_ros.conversions import rollout_from_msg

    from .session import GoalLost, collect_rollouts

    from aa_core import skills

    runnable = [s for s in args.skills if s in skills.REGISTRY and skills.REGISTRY[s].executor]
    if not runnable:
        return ["", f"rollouts: none of {', '.join(args.skills)} has a full-robot executor"], {}
    skill = runnable[0]
    rollouts = {"bank": [], "baseline": []}
    walls = {"bank": 0.0, "baseline": 0.0}
    per_asset, failures = [], []
    stems = [pathlib.Path(r["asset"]).stem for r in reports]
    for r in reports:
        if not r["success"] or not r.get("bag_path"):
            continue
        goal = CollectRollouts.Goal(bag_path=r["bag_path"], skill=skill, embodiment=args.embodiment or "",
                                    episodes=args.rollouts, seed=args.seed, baseline=True)
        try:
            _, result = collect_rollouts(session, goal, r["asset"])
        except GoalLost as exc:
            failures.append((r["asset"], str(exc)))
            continue
        if not result.success:
            failures.append((r["asset"], result.message))
            continue
        got = {"bank": [], "baseline": []}
        for _, _, _, msg in read_messages(result.bag_path, topics=[qos.ROLLOUT_TOPIC]):
            ro = rollout_from_msg(msg)
            got[ro.policy].append(ro)
        for policy, metrics in (("bank", result.metrics), ("baseline", result.baseline_metrics)):
            walls[policy] += {m.name: m.value for m in metrics}.get("wall_time", 0.0)
            rollouts[policy] += got[policy]
        bank_m = collection_metrics(got["bank"], 1.0)
        path = pathlib.Path(r["asset"])
        # files of one name (the scene suite's scene.urdf) are told apart by their folders
        name = path.parent.name if stems.count(path.stem) > 1 else path.stem
        per_asset.append((name, bank_m, collection_metrics(got["baseline"], 1.0), len(result.dropped_candidates)))
    m = {k: collection_metrics(v, walls[k]) for k, v in rollouts.items()}

    def pct(x):
        return "-" if x != x else f"{100 * x:.1f}"

    def num(x, fmt):
        return "-" if x != x else format(x, fmt)

    pb, pn = PAPER_ROLLOUTS["bank"], PAPER_ROLLOUTS["baseline"]
    lines = [
        "",
        f"rollouts: {len(per_asset)} assets x {args.rollouts} episodes per policy on the full arm, "
        f"{getattr(args, 'workers', None) or 2} workers",
        f"{'asset':<22} {'bank Exec@1 %':>14} {'Exec %':>7} {'Data %':>7} {'base Data %':>12} {'dropped':>8}",
    ]
    for name, b, n, dropped in per_asset:
        lines.append(f"{name:<22} {pct(b['exec_first']):>14} {pct(b['exec_fallback']):>7} "
                     f"{pct(b['data_success']):>7} {pct(n['data_success']):>12} {dropped:>8}")
    lines += [
        "",
        f"{'policy':<9} {'episodes':>8} {'Exec@1 %':>9} {'Exec % (paper)':>15} {'Data Succ. % (paper)':>21} "
        f"{'Traj./h (paper)':>16} {'Att./Succ. (paper)':>19}",
    ]
    for policy, ref in (("bank", pb), ("baseline", pn)):
        x = m[policy]
        exec_ref = f"({skills.REGISTRY[skill].paper.exec_rate:g})" if policy == "bank" else ""
        lines.append(f"{policy:<9} {x['episodes']:>8.0f} {pct(x['exec_first']):>9} {pct(x['exec_fallback']):>6} "
                     f"{exec_ref:>8} {pct(x['data_success']):>12} {'(' + format(ref[0], 'g') + ')':>8} "
                     f"{num(x['traj_per_hour'], '.0f'):>7} {'(' + format(ref[1], 'g') + ')':>8} "
                     f"{num(x['attempts_per_success'], '.2f'):>10} {'(' + format(ref[2], 'g') + ')':>8}")
    lines.append(f"rollout failures: {len(failures)}")
    lines += [f"  {a}: {msg}" for a, msg in failures]
    return lines, {"metrics": m, "per_asset": [(a, b, n, d) for a, b, n, d in per_asset], "failures": failures}
