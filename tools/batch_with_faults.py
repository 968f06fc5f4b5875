"""A long batch with broken assets mixed in and a validator killed part-way.

    .venv/bin/python tools/batch_with_faults.py [--good 45] [--budget 400] [--out DIR]

Runs ``aa up`` and ``aa annotate`` over pybullet_data's first ``--good``
random_urdfs (168, whose vertices are NaN, is one of the broken ones) with
five broken assets mixed in, SIGKILLs one validator once a quarter of the
assets are done, and samples the memory of every node. It prints what each
asset got and exits non-zero unless every good asset has a bag with banks,
every broken one a failure naming its problem, and no bag holds a candidate
twice.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import threading
import time

import pybullet_data
import trimesh

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
AA = pathlib.Path(sys.executable).parent / "aa"
DATA = pathlib.Path(pybullet_data.getDataPath())


def broken_assets(folder: pathlib.Path) -> dict:
    """Five broken assets -> the text their failure must contain."""
    (folder / "junk.obj").write_bytes(b"\x00\x01 not a mesh \xff" * 50)
    trimesh.creation.box(extents=(60.0, 50.0, 90.0)).export(folder / "box_in_mm.stl")
    return {
        str(folder / "missing.urdf"): "asset file not found",
        str(folder / "junk.obj"): "junk.obj",
        str(DATA / "random_urdfs" / "168" / "168.urdf"): "NaN",
        str(DATA / "gripper" / "wsg50_one_motor_gripper_free_base.sdf"): "crashed (SIGSEGV)",
        str(folder / "box_in_mm.stl"): "wrong units",
    }


def node_pids(parent: int) -> dict:
    """Node name -> pid of the node processes under ``parent`` (the ``aa up`` process)."""
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid=,args="], capture_output=True, text=True).stdout
    pids = {}
    for line in out.splitlines():
        pid, ppid, args = line.strip().split(None, 2)
        if int(ppid) == parent and " -m aa_" in args:
            module = args.split(" -m ", 1)[1].split()[0]
            name = next((a.split(":=")[1] for a in args.split() if a.startswith("worker_id:=")), module)
            pids[name] = int(pid)
    return pids


def rss_mb(pid: int) -> float:
    try:
        for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except FileNotFoundError:
        pass
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--good", type=int, default=45)
    ap.add_argument("--budget", type=int, default=400)
    ap.add_argument("--out", default="")
    ap.add_argument("--validators", type=int, default=2)
    args = ap.parse_args()

    from aa_cli.graph import random_domain
    from aa_ros import qos
    from aa_ros.bag import read_messages

    scratch = pathlib.Path(tempfile.mkdtemp(prefix="aa-broken-"))
    out = pathlib.Path(args.out or tempfile.mkdtemp(prefix="aa-batch-")).resolve()
    broken = broken_assets(scratch)
    good = [str(DATA / "random_urdfs" / f"{i:03d}" / f"{i:03d}.urdf") for i in range(200)
            if i != 168][:args.good]
    assets = list(good)
    for k, path in enumerate(broken):  # spread through the batch
        assets.insert((k + 1) * len(assets) // (len(broken) + 1), path)

    domain = str(random_domain())
    up = subprocess.Popen([str(AA), "up", "--domain", domain, "--validators", str(args.validators),
                           "--out", str(out), "--logs", "--asset-root", str(scratch),
                           "--asset-root", str(DATA)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    up_lines = []
    threading.Thread(target=lambda: up_lines.extend(up.stdout), daemon=True).start()
    logs = out / "logs"
    deadline = time.monotonic() + 180
    while not all((logs / f"{n}.log").is_file() and "ready" in (logs / f"{n}.log").read_text()
                  for n in ("aa_candidate_node", "aa_vl_node", *(f"aa_validator_{i}" for i in range(args.validators)))):
        if time.monotonic() > deadline or up.poll() is not None:
            print("aa up did not come up:", "".join(up_lines))
            return 2
        time.sleep(0.5)
    memory, killed, done = {}, [], threading.Event()

    def watch():
        while not done.wait(5.0):
            pids = node_pids(up.pid)
            for name, pid in pids.items():
                memory.setdefault(name, []).append(rss_mb(pid))
            bags = sum(1 for p in out.iterdir() if p.is_dir() and p.name != "logs")
            if not killed and bags >= len(good) // 4 and "worker_0" in pids:
                os.kill(pids["worker_0"], signal.SIGKILL)
                killed.append((time.strftime("%H:%M:%S"), bags))

    threading.Thread(target=watch, daemon=True).start()
    t0 = time.monotonic()
    try:
        run = subprocess.run([str(AA), "annotate", *assets, "--domain", domain, "--budget", str(args.budget),
                              "--out", str(out), "--json"], capture_output=True, text=True)
    finally:
        done.set()
        up.send_signal(signal.SIGINT)
        try:
            up.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(up.pid, signal.SIGKILL)
    wall = time.monotonic() - t0
    if run.returncode not in (0, 1) or not run.stdout.strip():
        print(run.stdout, run.stderr, sep="\n")
        return 2
    reports = {r["asset"]: r for r in json.loads(run.stdout)["assets"]}
    problems = []
    banks = candidates = 0
    for path in good:
        r = reports.get(path)
        if r is None or not r["success"]:
            problems.append(f"{path}: expected banks, got {r and r['message']}")
            continue
        ids = [c.candidate_id for _, _, _, m in read_messages(r["bag_path"], topics=[qos.BANK_TOPIC])
               for c in m.candidates]
        if not ids or len(ids) != len(set(ids)):
            problems.append(f"{path}: {len(ids)} candidates, {len(ids) - len(set(ids))} twice")
        banks += 1
        candidates += len(ids)
    for path, needle in broken.items():
        r = reports.get(path)
        if r is None or r["success"] or needle not in r["message"]:
            problems.append(f"{path}: expected a failure naming {needle!r}, got {r and r['message']}")
    print(f"{len(assets)} assets in {wall / 60:.1f} min (budget {args.budget}, {args.validators} validators)")
    print(f"good: {banks}/{len(good)} with banks, {candidates} retained candidates, none twice"
          if not problems else "PROBLEMS:\n  " + "\n  ".join(problems))
    for path in broken:
        print(f"broken {pathlib.Path(path).name}: {reports[path]['message'] if path in reports else '-'}")
    print(f"validator worker_0 SIGKILLed at {killed[0][0]} after {killed[0][1]} bags" if killed
          else "no validator was killed")
    print("restarts: " + ("; ".join(line.strip() for line in up_lines if "restarting" in line) or "none"))
    print("resident memory (MB) at 0 / 25 / 50 / 75 / 100 % of the run:")
    for name, series in sorted(memory.items()):
        at = [series[min(len(series) - 1, k * len(series) // 4)] for k in range(4)] + [series[-1]]
        print(f"  {name:24s} " + " ".join(f"{v:7.0f}" for v in at))
    print(f"bags and logs: {out}")
    return 1 if problems or not killed else 0


if __name__ == "__main__":
    sys.exit(main())
