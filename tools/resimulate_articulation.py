"""Re-simulate retained articulation trajectories from bags in fresh worlds.

    .venv/bin/python tools/resimulate_articulation.py BAG_FOLDER [PER_BAG] [EMBODIMENT]

For every asset's bags under BAG_FOLDER (what `aa bench --out` or `aa annotate --out` writes), a seeded
random sample of at most PER_BAG (default 10) retained ``articulation`` candidates is run again from
the waypoints stored in the bag (:func:`aa_core.skills.articulation.validation.resimulate`), twice:
in a new world with the validation's protocol, and in one whose parts are 1.2 times as dense with 1.2
times the joint friction and damping and 0.9 times the lateral friction (a slipperier grip, which the
validation's margin re-test does not vary). Prints the ones that reach the joint-progress criterion
per bag and over all.
"""
import pathlib
import random
import sys

from aa_core.assets.loading import load_asset
from aa_core.embodiment import load_embodiment
from aa_core.skills import get
from aa_core.skills.articulation.validation import resimulate
from bag_banks import retained_once

# (scale of density, joint friction and damping; scale of lateral friction)
VARIANTS = {"same protocol": (1.0, 1.0), "stressed": (1.2, 0.9)}


def main(folder: str, per_bag: int = 10, embodiment: str = "franka_panda") -> int:
    view = get("articulation").configure(load_embodiment(embodiment))
    tried, passed = 0, [0, 0]
    bags = sorted(p for p in pathlib.Path(folder).iterdir() if p.is_dir() and (p / "metadata.yaml").exists())
    for bag, banks, retained in retained_once(bags, "articulation"):
        sample = random.Random(0).sample(retained, min(per_bag, len(retained)))
        asset = load_asset(banks[0].asset_uri)
        ok = [sum(c.validation.passed for c in resimulate(sample, asset, view, *variant))
              for variant in (VARIANTS["same protocol"], VARIANTS["stressed"])]
        print(f"{bag.name}: {ok[0]}/{len(sample)} same protocol, {ok[1]}/{len(sample)} stressed, "
              f"of {len(retained)} retained", flush=True)
        tried, passed = tried + len(sample), [a + b for a, b in zip(passed, ok)]
    for (name, _), n in zip(VARIANTS.items(), passed):
        print(f"{name}: reached the criterion {n}/{tried} = {100 * n / max(tried, 1):.1f}%")
    return 0


if __name__ == "__main__":
    args = sys.argv[1:]
    sys.exit(main(args[0], *([int(args[1])] if len(args) > 1 else []), *args[2:3]))
