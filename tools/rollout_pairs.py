"""Full-robot episodes of the pairwise banks in a folder of bags: Exec with fallback, per bag and over all.

    .venv/bin/python tools/rollout_pairs.py BAG_FOLDER SKILL [EPISODES] [EMBODIMENT]

For every bag under BAG_FOLDER (what `aa bench --pairs` or `aa annotate --partner` writes) holding
SKILL's banks (insertion or hanging), EPISODES (default 3) seeded episodes of the ranked bank on the
embodiment's arm (:class:`aa_core.skills.pairwise.executor.EpisodeRunner`, the executor the rollout
node runs), the partner loaded from the file the banks name. Prints, per bag, success/executed
attempts of each episode, then episodes, successes, successes at the first executed candidate and
executed candidates over all.
"""
import logging
import pathlib
import sys
import time

from aa_core.assets.loading import load_asset
from aa_core.banks.ranking import ranked_candidates
from aa_core.embodiment import load_embodiment
from aa_core.skills import REGISTRY
from aa_core.skills.pairwise.executor import EpisodeRunner
from aa_rollout_node.collection import banks_for, latest_banks, partner_of
from aa_ros import qos
from aa_ros.bag import read_messages, topic_name
from aa_ros.conversions import bank_from_msg


def main(folder: str, skill: str, episodes: int = 3, embodiment: str = "franka_panda") -> int:
    view = REGISTRY[skill].configure(load_embodiment(embodiment))
    runner = EpisodeRunner(view, logging.getLogger("rollout_pairs"))
    total = ok = first = executed = 0
    wall = 0.0
    try:
        for bag in sorted(p for p in pathlib.Path(folder).iterdir() if p.is_dir() and (p / "metadata.yaml").exists()):
            banks, annotations = [], []
            for topic, _, _, msg in read_messages(bag, topics=(qos.BANK_TOPIC, qos.ANNOTATION_TOPIC)):
                (banks if topic == topic_name(qos.BANK_TOPIC) else annotations).append(msg)
            chosen = banks_for(latest_banks(banks), skill, embodiment)
            if not chosen or not any(b.candidates for b in chosen):
                continue
            partner = partner_of(chosen, annotations)
            active, passive = load_asset(chosen[0].asset_uri), load_asset(partner.uri)
            candidates = ranked_candidates([bank_from_msg(m) for m in chosen], skill)
            row = []
            for seed in range(episodes):
                t = time.monotonic()
                r = runner.run(active, candidates, "bank", seed, seed, partner=passive)
                wall += time.monotonic() - t
                total, ok, executed = total + 1, ok + r.success, executed + r.attempts
                first += bool(r.success and r.attempts == 1)
                row.append(f"{int(r.success)}/{r.attempts}")
            print(f"{bag.name}: {' '.join(row)}", flush=True)
    finally:
        runner.close()
    print(f"episodes {total}, succeeded {ok} ({100.0 * ok / max(total, 1):.1f}%), at the first executed "
          f"candidate {first}, candidates executed {executed}, {wall / max(total, 1):.1f} s per episode")
    return 0 if total else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4]), *sys.argv[4:5]))
