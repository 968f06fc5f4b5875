"""`aa`: annotate assets, run the graph, inspect and replay bags.

    aa annotate ASSET... [--partner PASSIVE] [--skills grasp] [--embodiment franka_panda] [--out DIR] [--seed N]
                [--json]
    aa rollout BAG_OR_ASSET [--episodes N] [--seed S] [--baseline] [--workers W] [--json]
    aa up [--domain N] [--validators N] [--optimizers N] [--asset-root DIR]...
    aa bank BAG
    aa scene LAYOUT [--seed S] [--out DIR] [--sealed]
    aa replay BAG
    aa export BAG --format {acronym,annotation,hdf5,moveit} --out DIR [--json]

Everything after --ros-args goes to ROS: to the nodes of a graph the command starts and to its
own client, e.g. `aa up --ros-args -r __ns:=/left --params-file mine.yaml` runs a graph in the
/left namespace with mine.yaml's parameters, and `aa annotate MUG --domain 0 --ros-args -r
__ns:=/left` uses it.
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import pathlib
import re
import signal
import sys
import threading
import time

from aa_core import skills

from .graph import Graph
from .session import BatchRunner, GraphSession, as_bag, collect_rollouts, ros_argv


# splits a list file's line "ACTIVE --partner PASSIVE"; a path may hold spaces, so no shell-style split
PARTNER_FLAG = re.compile(r"(?:^|\s+)--partner(?:\s+|$)")


def expand_assets(items, partner: str = None) -> list:
    """Paths, globs, and list files (``@file`` or ``*.txt``: one asset per line, # comments).

    A list file's line may be ``ACTIVE --partner PASSIVE`` (paths relative to the list file): that
    item is the tuple ``(active, passive)``. ``partner`` (``--partner``) pairs every other item with
    it. Items without a partner stay path strings.

    Raises
    ------
    OSError
        A list file cannot be read.
    ValueError
        A list file's line has ``--partner`` but no path on one side of it.
    """
    out = []

    def add(active, passive):
        out.append((active, passive) if passive else active)

    for item in items:
        if item.startswith("@") or item.endswith((".txt", ".list")):
            listing = pathlib.Path(item.lstrip("@"))
            base = listing.parent

            def near(path):
                return path if pathlib.Path(path).is_absolute() else str(base / path)

            for number, line in enumerate(listing.read_text().splitlines(), 1):
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                sides = PARTNER_FLAG.split(line, maxsplit=1)
                if len(sides) == 1:
                    add(near(line), partner)
                    continue
                active, passive = (s.strip() for s in sides)
                if not active or not passive:
                    raise ValueError(f"{listing}:{number}: {line!r}: write ACTIVE --partner PASSIVE")
                add(near(active), near(passive))
            continue
        matches = sorted(glob.glob(item)) if any(ch in item for ch in "*?[") else []
        for path in matches or [item]:
            add(path, partner)
    return out


def cmd_annotate(args) -> int:
    from aa_core.banks.metrics import format_rows, skill_rows

    try:
        assets = expand_assets(args.assets, args.partner)
    except OSError as exc:
        print(f"error: cannot read asset list: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: asset list: {exc}", file=sys.stderr)
        return 2
    if not assets:
        print("error: no assets given", file=sys.stderr)
        return 2
    try:
        with GraphSession(args, inputs=assets) as session:
            t0 = time.monotonic()
            reports = BatchRunner(session, args, assets).run()
            wall = time.monotonic() - t0
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    pairs = [p for r in reports for p in r.pop("_pairs")]
    rows = skill_rows(pairs, wall_seconds=wall)
    if args.json:
        json.dump({"domain": session.domain, "wall_time": wall, "assets": reports,
                   "skills": {k: v.__dict__ for k, v in rows.items()}}, sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        for r in reports:
            with_partner = f" (partner {r['partner']})" if r["partner"] else ""
            print(r["_table"] if r["success"] else f"{r['asset']}{with_partner}: FAILED: {r['message']}")
            if r["success"]:
                print(f"bag: {r['bag_path']}")
        if len(reports) > 1:
            print(f"\nbatch of {len(reports)} assets in {wall:.1f} s")
            print(format_rows(rows))
    return 0 if all(r["success"] for r in reports) else 1


def up_asset_roots(args) -> list:
    """``aa up``'s asset roots: every ``--asset-root``, else the working directory and pybullet_data's."""
    import pybullet_data

    return args.asset_root or [os.getcwd(), pybullet_data.getDataPath()]


def cmd_up(args) -> int:
    """Run the graph until SIGINT/SIGTERM, restarting nodes that die; 1 if it cannot be kept up."""
    domain = args.domain if args.domain is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    graph = Graph(domain, args.validators, pathlib.Path(args.out),
                  log_dir=pathlib.Path(args.out) / "logs" if args.logs else None,
                  rollout_workers=args.workers, asset_roots=up_asset_roots(args), extra_params=args.ros_args,
                  optimizers=args.optimizers)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    graph.start()
    print(f"graph up on ROS domain {domain}: {len(graph.procs)} processes "
          f"({args.validators} validators, {args.optimizers} optimizers; the rollout node runs "
          f"{args.workers} workers); "
          f"bags under {graph.output_dir}; assets from {', '.join(graph.asset_roots)}; Ctrl-C stops", flush=True)
    code = 0
    while not stop.wait(0.5):
        graph.supervise()
        broken = graph.broken()
        if broken:
            print(f"{broken}; stopping the graph", file=sys.stderr, flush=True)
            code = 1
            break
    graph.stop()
    return code


COUNT_METRICS = ("episodes", "successes", "executable_episodes")


def _metric_text(name: str, value) -> str:
    # a ratio without a denominator (no success, nothing executable) is NaN: shown as "-"
    if value is None or math.isnan(value):
        return "-"
    if name in COUNT_METRICS:
        return str(int(round(value)))
    if name in ("traj_per_hour", "wall_time"):
        return f"{value:.1f}"
    return f"{value:.3f}"


def _json_metrics(metrics: dict) -> dict:
    """NaN (no denominator) becomes null, so the output is strict JSON."""
    return {k: (None if math.isnan(v) else v) for k, v in metrics.items()}


def format_rollout_metrics(bank: dict, baseline: dict = None) -> str:
    """The collection metrics as a small table: bank (and baseline) side by side."""
    from aa_core.rollout.metrics import METRIC_NAMES

    # table order; metrics the node sends beyond these follow them
    names = [k for k in METRIC_NAMES if k in bank or (baseline and k in baseline)]
    names += [k for k in list(bank) + list(baseline or {}) if k not in names]
    names = list(dict.fromkeys(names))
    width = max([len(n) for n in names] + [6])
    header = f"{'metric':<{width}} {'bank':>10}" + (f" {'baseline':>10}" if baseline is not None else "")
    rows = [header]
    for n in names:
        row = f"{n:<{width}} {_metric_text(n, bank.get(n)):>10}"
        if baseline is not None:
            row += f" {_metric_text(n, baseline.get(n)):>10}"
        rows.append(row)
    return "\n".join(rows)


def cmd_rollout(args) -> int:
    from aa_interfaces.action import CollectRollouts

    if args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    bag = as_bag(args.target)
    # what the annotate step (shared with `aa annotate`) reads from args
    args.skills, args.parallel = [args.skill], 1
    annotated = None
    try:
        with GraphSession(args, annotate=bag is None, rollouts=True, inputs=[args.target]) as session:
            if bag is None:
                (annotated,) = BatchRunner(session, args, [args.target]).run()
                annotated.pop("_pairs", None)
                annotated.pop("candidates", None)  # every retained candidate: `aa annotate --json` has them
                table = annotated.pop("_table", None)
                if not annotated["success"]:
                    if args.json:
                        json.dump({"domain": session.domain, "target": args.target, "annotate": annotated,
                                   "success": False, "message": f"annotation failed: {annotated['message']}"},
                                  sys.stdout, indent=1)
                        sys.stdout.write("\n")
                    else:
                        print(f"{args.target}: annotation FAILED: {annotated['message']}", file=sys.stderr)
                    return 1
                if table and not args.json:
                    print(table)
                    print(f"bag: {annotated['bag_path']}")
                path = pathlib.Path(args.target).expanduser()
                asset_uri = str(path.resolve()) if path.exists() else args.target
            goal = CollectRollouts.Goal(bag_path=str(bag) if bag is not None else "",
                                        asset_uri="" if bag is not None else asset_uri, skill=args.skill,
                                        embodiment=args.embodiment or "", episodes=args.episodes,
                                        seed=args.seed, baseline=args.baseline)
            status, result = collect_rollouts(session, goal, args.target)
    except RuntimeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    metrics = {m.name: m.value for m in result.metrics}
    baseline = {m.name: m.value for m in result.baseline_metrics} if args.baseline else None
    if args.json:
        report = {"domain": session.domain, "target": args.target, "annotate": annotated,
                  "success": bool(result.success), "message": result.message, "bag_path": result.bag_path,
                  "vqa_path": result.vqa_path, "episodes": int(result.episodes), "metrics": _json_metrics(metrics),
                  "baseline_metrics": _json_metrics(baseline or {}),
                  "dropped_candidates": list(result.dropped_candidates)}
        json.dump(report, sys.stdout, indent=1, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(result.message if result.success else f"rollouts FAILED: {result.message}")
        if metrics:
            print(format_rollout_metrics(metrics, baseline))
        if result.dropped_candidates:
            print(f"dropped candidates: {len(result.dropped_candidates)}")
        if result.bag_path:
            print(f"bag: {result.bag_path}")
        if result.vqa_path:
            print(f"vqa: {result.vqa_path}")
    return 0 if result.success else 1


def cmd_scene(args) -> int:
    """Write a room-scale scene of navigation's suite and print its URDF's path."""
    from aa_core.assets.scenes import LAYOUTS, room_scene, two_rooms
    from aa_core.export.episodes import stdout_to_stderr

    folder = pathlib.Path(args.out).expanduser().resolve()
    with stdout_to_stderr():   # scene-synthesizer prints while it builds
        if args.layout == "two_rooms":
            truth = two_rooms(args.seed, folder, doorway=not args.sealed)
        else:
            truth = room_scene(args.layout, args.seed, folder, doorway=not args.sealed)
    print(truth.urdf)
    if not args.quiet:
        rooms = ", ".join(truth.layouts)
        print(f"{len(truth.objects)} objects, {len(truth.rooms)} room(s) ({rooms}); layouts: "
              f"{', '.join(LAYOUTS)}, two_rooms", file=sys.stderr)
    return 0


def cmd_bank(args) -> int:
    from aa_ros.bag import read_messages
    from aa_ros import qos

    n = 0
    for _, _, _, msg in read_messages(args.bag, topics=[qos.BANK_TOPIC]):
        n += 1
        f = msg.funnel
        print(f"{msg.bank_id}\n  asset {msg.asset_uri}\n  skill {msg.skill}  anchor {msg.anchor_id}  "
              f"embodiment {msg.embodiment}  link {msg.ee_link}  frame {msg.header.frame_id}\n"
              f"  funnel: generated {f.generated}  geometry-feasible {f.geometry_feasible}  "
              f"ik-feasible {f.ik_feasible}  physics-validated {f.physics_validated}  "
              f"retained {f.retained}\n  candidates {len(msg.candidates)}  wall time {msg.wall_time:.1f} s")
    if n == 0:
        print(f"{args.bag}: no banks on {qos.BANK_TOPIC}", file=sys.stderr)
        return 1
    return 0


def cmd_replay(args) -> int:
    import rclpy

    from aa_ros import qos
    from aa_ros.bag import read_messages

    domain = args.domain if args.domain is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    rclpy.init(args=ros_argv(args.ros_args), domain_id=domain)
    node = rclpy.create_node("aa_replay")
    pubs = {}
    n = 0
    try:
        for topic, _, _, msg in read_messages(args.bag):
            if topic not in pubs:
                # the profile the graph publishes the topic with, so subscribers written for
                # the live graph (latched banks, annotations, markers, rollouts) match
                # relative, so that `--ros-args -r __ns:=...` republishes into that graph
                pubs[topic] = node.create_publisher(type(msg), topic.lstrip("/"), qos.topic_qos(topic))
            pubs[topic].publish(msg)
            n += 1
        print(f"republished {n} messages on {sorted(pubs)} (domain {domain}); "
              f"holding for {args.hold:.0f} s for late subscribers", flush=True)
        end = time.monotonic() + args.hold
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _bench(args) -> int:
    from .bench import cmd_bench

    return cmd_bench(args)


def _export(args) -> int:
    from .export import cmd_export

    return cmd_export(args)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="aa", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    cores = os.cpu_count() or 1
    private_roots = ("folder a graph this command starts may read assets and bags from (repeatable); "
                     "it reads nothing outside its roots. Its roots: the folders of the given assets and "
                     "bags, pybullet_data's folder, --out, and these")

    a = sub.add_parser("annotate", help="annotate assets and write one bag per asset")
    a.add_argument("assets", nargs="+",
                   help="mesh or URDF paths, globs, or list files (@file or *.txt, one asset per line)")
    first = skills.implemented()[0]
    executable = [s for s in skills.implemented() if skills.get(s).executor]
    a.add_argument("--partner", default=None, metavar="PASSIVE",
                   help="passive object the pairwise skills act on with each asset (a peg's hole, a mug's "
                        "rack); a list file's line may name its own: ACTIVE --partner PASSIVE")
    a.add_argument("--skills", nargs="+", default=None, metavar="SKILL",
                   help=f"skill families: {', '.join(skills.implemented())} (default: {first}; for an asset "
                        "with a partner: the pairwise skills)")
    a.add_argument("--embodiment", default="", help="embodiment name under config/embodiments")
    a.add_argument("--out", default="annotations",
                   help="folder for bags when this command starts the graph (default ./annotations)")
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--budget", type=int, default=0, help="candidates per skill (0: configured default)")
    a.add_argument("--json", action="store_true", help="print figures and every retained candidate as JSON")
    a.add_argument("--domain", type=int, default=None,
                   help="ROS domain of a running graph (default: $ROS_DOMAIN_ID if set, else a private graph on a "
                        "random domain that discovers only this machine)")
    a.add_argument("--validators", type=int, default=cores, help=f"validator processes (default {cores})")
    a.add_argument("--optimizers", type=int, default=cores, help=f"optimizer processes (default {cores})")
    a.add_argument("--parallel", type=int, default=2,
                   help="assets annotated at once, sharing the optimizer and validator pools (default 2)")
    a.add_argument("--logs", action="store_true", help="keep node logs under OUT/logs")
    a.add_argument("--asset-root", action="append", metavar="DIR", help=private_roots)
    a.set_defaults(func=cmd_annotate)

    u = sub.add_parser("up", help="run the graph until stopped",
                       description="Run the graph until stopped. Arguments after --ros-args go to every node, "
                                   "e.g. --ros-args -r __ns:=/left --params-file mine.yaml -p "
                                   "embodiments.franka_panda.skills.grasp.validation.lateral_friction:=1.5")
    u.add_argument("--domain", type=int, default=None, help="ROS domain (default $ROS_DOMAIN_ID or 0)")
    u.add_argument("--validators", type=int, default=cores)
    u.add_argument("--optimizers", type=int, default=cores)
    u.add_argument("--out", default="annotations")
    u.add_argument("--logs", action="store_true")
    u.add_argument("--workers", type=int, default=2, help="rollout worker processes (default 2)")
    u.add_argument("--asset-root", action="append", metavar="DIR",
                   help="folder the nodes may read assets and bags from (repeatable); a file outside "
                        "every root is refused (default: the working directory and pybullet_data's folder)")
    u.set_defaults(func=cmd_up)

    ro = sub.add_parser("rollout", help="execute an asset's bank candidates on the full arm and record rollouts")
    ro.add_argument("target", metavar="BAG_OR_ASSET",
                    help="a bag holding banks, or an asset to annotate first (mesh or URDF)")
    ro.add_argument("--episodes", type=int, default=10, help="episodes per policy (default 10)")
    ro.add_argument("--seed", type=int, default=0, help="episode k uses seed + k; also the annotation seed")
    ro.add_argument("--embodiment", default="", help="embodiment name under config/embodiments")
    ro.add_argument("--skill", default=executable[0],
                    help=f"skill whose banks are executed: {', '.join(executable)} (default {executable[0]})")
    ro.add_argument("--baseline", action="store_true",
                    help="also run the no-annotation baseline on the same scenes")
    ro.add_argument("--workers", type=int, default=None,
                    help="rollout worker processes when this command starts the graph (default 2)")
    ro.add_argument("--budget", type=int, default=0, help="candidates per skill when annotating (0: default)")
    ro.add_argument("--out", default="annotations",
                    help="folder for bags when this command starts the graph (default ./annotations)")
    ro.add_argument("--json", action="store_true", help="print the result as one JSON object")
    ro.add_argument("--domain", type=int, default=None,
                    help="ROS domain of a running graph (default: $ROS_DOMAIN_ID if set, else a private graph on a "
                        "random domain that discovers only this machine)")
    ro.add_argument("--validators", type=int, default=cores, help=f"validator processes (default {cores})")
    ro.add_argument("--optimizers", type=int, default=cores, help=f"optimizer processes (default {cores})")
    ro.add_argument("--logs", action="store_true", help="keep node logs under OUT/logs")
    ro.add_argument("--asset-root", action="append", metavar="DIR", help=private_roots)
    ro.set_defaults(func=cmd_rollout)

    from aa_core.assets.scenes import LAYOUTS

    sc = sub.add_parser("scene", help="write a room-scale scene (a scene-synthesizer kitchen in a room) as a URDF")
    sc.add_argument("layout", choices=list(LAYOUTS) + ["two_rooms"],
                    help="a kitchen layout in a room with a doorway, or two_rooms: two kitchens sharing a wall")
    sc.add_argument("--seed", type=int, default=0)
    sc.add_argument("--out", default="scenes", help="folder the scene is written under (default ./scenes)")
    sc.add_argument("--sealed", action="store_true", help="no doorway (two_rooms: in the shared wall)")
    sc.add_argument("--quiet", action="store_true", help="print the URDF's path only")
    sc.set_defaults(func=cmd_scene)

    b = sub.add_parser("bank", help="summarise the banks in a bag")
    b.add_argument("bag")
    b.set_defaults(func=cmd_bank)

    bn = sub.add_parser("bench", help="the paper's table over a suite of real assets, with the PyBullet bound")
    bn.add_argument("--random", type=int, default=100, help="first N of pybullet_data's random_urdfs")
    bn.add_argument("--no-everyday", action="store_true", help="leave out the everyday objects")
    bn.add_argument("--household", action="store_true", help="add robosuite's household meshes (bottle, can, ...)")
    bn.add_argument("--large", type=int, default=0,
                    help="add the first N random_urdfs large enough for two hands (box: longest side >= 15 cm, "
                         "middle >= 8 cm)")
    bn.add_argument("--articulated", type=int, default=0, metavar="SEEDS",
                    help="add scene-synthesizer's articulated furniture: every kind at seeds 0..SEEDS-1, "
                         "exported under OUT/articulated")
    bn.add_argument("--pairs", type=int, default=0, metavar="SEEDS",
                    help="the pairwise skills' suites: generated pegs and holes (round, square, triangle at 1, 2 "
                         "and 4 mm) and the shape sorter for insertion, the ring and the mug on hooks, mug trees "
                         "and wall pegs for hanging, at seeds 0..SEEDS-1, written under OUT/pairs")
    bn.add_argument("--scenes", type=int, default=0, metavar="SEEDS",
                    help="navigation's suite: scene-synthesizer's seven kitchen layouts, each in a room with a "
                         "doorway, and two kitchens in two rooms joined by a doorway, at seeds 0..SEEDS-1, written "
                         "under OUT/scenes (needs a mobile-base embodiment: --embodiment fetch)")
    bn.add_argument("--skills", nargs="+", default=None, metavar="SKILL",
                    help="skill families (default: every implemented one the embodiment serves)")
    bn.add_argument("--embodiment", default="")
    bn.add_argument("--budget", type=int, default=0)
    bn.add_argument("--seed", type=int, default=0)
    bn.add_argument("--out", default="bench")
    bn.add_argument("--domain", type=int, default=None,
                    help="ROS domain of a running graph (default: $ROS_DOMAIN_ID if set, else a private "
                         "graph on a random domain that discovers only this machine)")
    bn.add_argument("--validators", type=int, default=cores)
    bn.add_argument("--optimizers", type=int, default=cores)
    bn.add_argument("--parallel", type=int, default=2)
    bn.add_argument("--logs", action="store_true")
    bn.add_argument("--json-out", default="", help="also write the figures to this JSON file")
    bn.add_argument("--rollouts", type=int, default=0,
                    help="then execute each asset's bank on the full arm for N episodes, "
                         "against the no-annotation baseline on the same scenes (0: skip)")
    bn.add_argument("--workers", type=int, default=None, help="rollout worker processes (default 2)")
    bn.add_argument("--asset-root", action="append", metavar="DIR", help=private_roots)
    bn.set_defaults(func=_bench, json=False)

    r = sub.add_parser("replay", help="republish a bag's banks, annotations, markers and rollouts on their topics")
    r.add_argument("bag")
    r.add_argument("--domain", type=int, default=None)
    r.add_argument("--hold", type=float, default=10.0, help="seconds to stay up after publishing")
    r.set_defaults(func=cmd_replay)

    from .export import FORMATS

    ex = sub.add_parser("export", help="write a bag's grasps, annotations or rollouts as dataset files")
    ex.add_argument("bag", help="an annotation bag or a rollout bag (rosbag2 folder or .mcap file)")
    ex.add_argument("--format", required=True, choices=FORMATS,
                    help="acronym: ACRONYM/GraspGen grasp files (HDF5 + JSON) with the rejected candidates the "
                         "bag recorded; annotation: per-asset JSON beside a copy of the asset; hdf5: rollouts as "
                         "HDF5 episodes with rendered RGB frames; moveit: moveit_msgs/Grasp messages in a bag")
    ex.add_argument("--out", required=True, metavar="DIR", help="folder to write into (created)")
    ex.add_argument("--json", action="store_true", help="print what was written as one JSON object")
    ex.add_argument("--fps", type=float, default=10.0, help="hdf5: rendered frames per second (default 10)")
    ex.add_argument("--size", type=int, default=128, help="hdf5: frame width and height in pixels (default 128)")
    ex.add_argument("--no-rgb", action="store_true", help="hdf5: no rendered frames (joint data only)")
    ex.set_defaults(func=_export)
    return ap


def split_ros_args(argv):
    """(the command's arguments, the ROS arguments after ``--ros-args``, without it)."""
    argv = list(argv)
    if "--ros-args" not in argv:
        return argv, []
    i = argv.index("--ros-args")
    return argv[:i], argv[i + 1:]


def main(argv=None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    args.ros_args = ros_args
    for pool in ("validators", "optimizers"):
        if getattr(args, pool, 1) < 1:
            print(f"error: --{pool} must be >= 1", file=sys.stderr)
            return 2
    if getattr(args, "workers", None) is not None and args.workers < 1:
        print("error: --workers must be >= 1", file=sys.stderr)
        return 2
    for root in getattr(args, "asset_root", None) or []:
        if not pathlib.Path(root).expanduser().is_dir():
            print(f"error: --asset-root {root}: not a folder", file=sys.stderr)
            return 2
    try:
        return args.func(args)
    except BrokenPipeError:  # output piped into head / less that closed early
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
