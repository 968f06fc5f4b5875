"""`aa`: annotate assets, run the graph, inspect and replay bags.

    aa annotate ASSET... [--skills grasp] [--embodiment franka_panda] [--out DIR] [--seed N] [--json]
    aa up [--domain N] [--validators N]
    aa bank BAG
    aa replay BAG
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import pathlib
import signal
import sys
import threading
import time

from aa_core.embodiment import CONFIG_DIR

from .graph import Graph, random_domain
from .summary import format_table, grasp_records, skill_figures

GRAPH_START_TIMEOUT = 60.0


def _expand_assets(items):
    out = []
    for item in items:
        matches = sorted(glob.glob(item)) if any(ch in item for ch in "*?[") else []
        out.extend(matches or [item])
    return out


def _progress(line: str) -> None:
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K" + line)
    else:
        sys.stderr.write(line + "\n")
    sys.stderr.flush()


def cmd_annotate(args) -> int:
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor

    from aa_interfaces.action import Annotate
    from aa_ros import qos

    assets = _expand_assets(args.assets)
    domain = args.domain if args.domain is not None else random_domain()
    out_dir = pathlib.Path(args.out).resolve()
    rclpy.init(args=None, domain_id=domain)
    node = rclpy.create_node("aa_cli")
    client = ActionClient(node, Annotate, qos.ANNOTATE_ACTION)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    graph = None
    try:
        if not client.wait_for_server(timeout_sec=1.0 if args.domain is not None else 0.0):
            sys.stderr.write(f"starting the graph on ROS domain {domain} "
                             f"({args.validators} validators)\n")
            graph = Graph(domain, args.validators, out_dir,
                          log_dir=out_dir / "logs" if args.logs else None).start()
            deadline = time.monotonic() + GRAPH_START_TIMEOUT
            while not client.wait_for_server(timeout_sec=0.5):
                if not graph.alive() or time.monotonic() > deadline:
                    sys.stderr.write("error: the graph did not come up (run with --logs to see why)\n")
                    return 2
            _wait_for_validators(node, deadline)
        reports, ok = [], True
        for asset in assets:
            report = _annotate_one(client, asset, args)
            ok &= report["success"]
            reports.append(report)
            if not args.json:
                if report["success"]:
                    print(format_table(asset, report["skills"]))
                    print(f"bag: {report['bag_path']}")
                else:
                    print(f"{asset}: FAILED: {report['message']}")
        if args.json:
            json.dump({"domain": domain, "assets": reports}, sys.stdout, indent=1)
            sys.stdout.write("\n")
        return 0 if ok else 1
    finally:
        if graph is not None:
            graph.stop()
        executor.shutdown()
        spinner.join(timeout=5.0)
        node.destroy_node()
        rclpy.try_shutdown()


def _wait_for_validators(node, deadline):
    from aa_ros import qos

    while time.monotonic() < deadline:
        if any(n.startswith(qos.VALIDATOR_PREFIX) for n, _ in node.get_service_names_and_types()):
            return
        time.sleep(0.2)


def _annotate_one(client, asset: str, args) -> dict:
    from aa_interfaces.action import Annotate

    path = pathlib.Path(asset).expanduser()
    goal = Annotate.Goal(asset_uri=str(path.resolve()) if path.exists() else asset,
                         skills=args.skills, embodiment=args.embodiment or "",
                         seed=args.seed, candidate_budget=args.budget)

    def on_feedback(msg):
        fb = msg.feedback
        c = fb.counts
        _progress(f"{path.name}: {fb.stage:<9} {100 * fb.fraction:5.1f}%  generated {c.generated} "
                  f"feasible {c.geometry_feasible} validated {c.physics_validated}")

    sent = client.send_goal_async(goal, feedback_callback=on_feedback)
    while not sent.done():
        time.sleep(0.01)
    handle = sent.result()
    if not handle.accepted:
        return {"asset": asset, "success": False, "message": "goal rejected"}
    res_future = handle.get_result_async()
    while not res_future.done():
        time.sleep(0.02)
    result = res_future.result().result
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    report = {"asset": asset, "success": bool(result.success), "message": result.message,
              "bag_path": result.bag_path, "skills": skill_figures(result.banks)}
    if args.json:
        report["grasps"] = grasp_records(result.banks)
    return report


def cmd_up(args) -> int:
    domain = args.domain if args.domain is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    graph = Graph(domain, args.validators, pathlib.Path(args.out),
                  log_dir=pathlib.Path(args.out) / "logs" if args.logs else None)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    graph.start()
    print(f"graph up on ROS domain {domain}: {len(graph.procs)} processes "
          f"({args.validators} validators); bags under {graph.output_dir}; Ctrl-C stops", flush=True)
    code = 0
    while not stop.wait(0.5):
        if not graph.alive():
            print("a node process exited; stopping the graph", file=sys.stderr)
            code = 1
            break
    graph.stop()
    return code


def cmd_bank(args) -> int:
    from aa_ros.bag import read_messages
    from aa_ros import qos

    n = 0
    for topic, type_name, stamp, msg in read_messages(args.bag):
        if topic != qos.BANK_TOPIC:
            continue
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
    rclpy.init(args=None, domain_id=domain)
    node = rclpy.create_node("aa_replay")
    pubs = {}
    n = 0
    try:
        for topic, _, _, msg in read_messages(args.bag):
            if topic not in pubs:
                profile = qos.MARKER_QOS if topic == qos.MARKER_TOPIC else qos.BANK_QOS
                pubs[topic] = node.create_publisher(type(msg), topic, profile)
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


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="aa", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    cores = os.cpu_count() or 1

    a = sub.add_parser("annotate", help="annotate assets and write one bag per asset")
    a.add_argument("assets", nargs="+", help="mesh or URDF paths (globs allowed)")
    a.add_argument("--skills", nargs="+", default=["grasp"], help="skill families (default: grasp)")
    a.add_argument("--embodiment", default="", help="embodiment name under config/embodiments")
    a.add_argument("--out", default="annotations", help="folder for bags (default ./annotations)")
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--budget", type=int, default=0, help="candidates per skill (0: configured default)")
    a.add_argument("--json", action="store_true", help="print figures and every retained grasp as JSON")
    a.add_argument("--domain", type=int, default=None,
                   help="ROS domain of a running graph (default: start a private graph on a random domain)")
    a.add_argument("--validators", type=int, default=cores, help=f"validator processes (default {cores})")
    a.add_argument("--logs", action="store_true", help="keep node logs under OUT/logs")
    a.set_defaults(func=cmd_annotate)

    u = sub.add_parser("up", help="run the graph until stopped")
    u.add_argument("--domain", type=int, default=None, help="ROS domain (default $ROS_DOMAIN_ID or 0)")
    u.add_argument("--validators", type=int, default=cores)
    u.add_argument("--out", default="annotations")
    u.add_argument("--logs", action="store_true")
    u.set_defaults(func=cmd_up)

    b = sub.add_parser("bank", help="summarise the banks in a bag")
    b.add_argument("bag")
    b.set_defaults(func=cmd_bank)

    r = sub.add_parser("replay", help="republish a bag's banks and markers on their topics")
    r.add_argument("bag")
    r.add_argument("--domain", type=int, default=None)
    r.add_argument("--hold", type=float, default=10.0, help="seconds to stay up after publishing")
    r.set_defaults(func=cmd_replay)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "validators", 1) < 1:
        print("error: --validators must be >= 1", file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except BrokenPipeError:  # output piped into head / less that closed early
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
