"""Re-simulate retained insertion and hanging candidates from bags in fresh worlds.

    .venv/bin/python tools/resimulate_pairs.py BAG_FOLDER [PER_BAG] [EMBODIMENT]

For every pairwise annotation's bag under BAG_FOLDER (what `aa bench --out` or `aa annotate --out`
writes), a seeded random sample of at most PER_BAG (default 10) retained candidates of each pairwise
skill is read back from the bag and run again in a new world (a fresh PyBullet client) holding the
active asset and its partner, both loaded again from the files the bag's annotations name, with the
skill's own trial and verdict. Prints the ones that pass per bag and over all.
"""
import logging
import pathlib
import random
import sys

from aa_core.assets.loading import load_asset
from aa_core.embodiment import load_embodiment
from aa_core.skills import REGISTRY
from aa_core.skills.pairwise.inprocess import simulate_pairs
from aa_ros import conversions, qos
from aa_ros.bag import read_messages, topic_name


def main(folder: str, per_bag: int = 10, embodiment: str = "franka_panda") -> int:
    emb = load_embodiment(embodiment)
    log = logging.getLogger("resimulate_pairs")
    pairwise = [name for name, s in REGISTRY.items() if s.pairwise]
    tried = passed = 0
    for bag in sorted(p for p in pathlib.Path(folder).iterdir() if p.is_dir() and (p / "metadata.yaml").exists()):
        messages = list(read_messages(bag))
        annotations = [m for topic, _, _, m in messages if topic == topic_name(qos.ANNOTATION_TOPIC)]
        banks = [m for topic, _, _, m in messages if topic == topic_name(qos.BANK_TOPIC) and m.skill in pairwise]
        if not banks or len(annotations) < 2:
            continue
        active, partner = (load_asset(a.asset_uri) for a in annotations[:2])
        for name in dict.fromkeys(b.skill for b in banks):
            skill = REGISTRY[name]
            view = skill.configure(emb)
            retained = [c for b in banks if b.skill == name for c in conversions.candidates_from_msg(b.candidates)]
            sample = random.Random(0).sample(retained, min(per_bag, len(retained)))
            again = simulate_pairs(skill, view, active, partner, sample, "resimulate", log)
            ok = sum(c.validation.passed for c in again)
            tried, passed = tried + len(again), passed + ok
            reasons = sorted({c.validation.failure_reason for c in again if not c.validation.passed})
            print(f"{bag.name} {name}: {ok}/{len(again)}" + (f" (failed: {', '.join(reasons)})" if reasons else ""))
    print(f"all: {passed}/{tried} = {100.0 * passed / max(tried, 1):.1f}% pass again")
    return 0 if tried else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], *(int(a) for a in sys.argv[2:3]), *sys.argv[3:4]))
