"""Re-simulate retained dexterous grasps from bags in a fresh hand world, with new gravity directions.

    .venv/bin/python tools/resimulate_dex.py BAG_FOLDER [PER_BAG] [EMBODIMENT]

For every bag under BAG_FOLDER (what `aa bench --out` or `aa annotate --out` writes), a seeded
random sample of at most PER_BAG (default 10) retained ``dex_grasp`` candidates is run again: the
floating-hand lift, then gravity at the robustness block's scale along directions drawn from a
different seed than the validator's. Prints held / tried per bag and over all.
"""
import logging
import pathlib
import random
import sys

from aa_core.assets.loading import load_asset
from aa_core.embodiment import load_embodiment
from aa_core.skills import get
from aa_core.skills.dex_grasp.candidates import hand_grasp_of, refine_contacts
from aa_core.skills.dex_grasp.validation import DexGraspWorld
from aa_core.skills.grasp.validation import trial_seed
from aa_ros import conversions, qos
from aa_ros.bag import read_messages, topic_name


def main(folder: str, per_bag: int = 10, embodiment: str = "allegro_right") -> int:
    view = get("dex_grasp").configure(load_embodiment(embodiment))
    tried = held = 0
    with DexGraspWorld(view, logging.getLogger("resimulate")) as world:
        for bag in sorted(p for p in pathlib.Path(folder).iterdir() if p.is_dir() and (p / "metadata.yaml").exists()):
            banks = [m for topic, _, _, m in read_messages(bag)
                     if topic == topic_name(qos.BANK_TOPIC) and m.skill == "dex_grasp"]
            retained = [c for b in banks for c in conversions.candidates_from_msg(b.candidates)]
            if not retained:
                continue
            world.set_object(load_asset(banks[0].asset_uri))
            ok = 0
            sample = random.Random(0).sample(retained, min(per_bag, len(retained)))
            for c in sample:
                grasp = refine_contacts(hand_grasp_of(c, view.hand), world.kin, world.sdf)
                # the validator's directions came from trial_seed(candidate_id); these are new ones
                ok += bool(world.sim.validate(grasp, world.sdf).passed
                           and world.sim.robustness(view.robustness, trial_seed(c.candidate_id) + 1).passed)
            print(f"{bag.name}: {ok}/{len(sample)} of {len(retained)} retained", flush=True)
            tried, held = tried + len(sample), held + ok
    print(f"held {held}/{tried} = {100 * held / max(tried, 1):.1f}%")
    return 0


if __name__ == "__main__":
    args = sys.argv[1:]
    sys.exit(main(args[0], *([int(args[1])] if len(args) > 1 else []), *args[2:3]))
