"""Which peg-hole clearances the insertion validator handles: a sweep over generated pairs.

Usage: ``.venv/bin/python tools/clearance_sweep.py [SEEDS] [OUT]`` (default 3 seeds, files under a temporary
folder).

For every shape (round, square, triangle with its grip), clearance per side
and seed, the generated pair (:func:`aa_core.assets.pairwise_kinds.peg_hole`)
goes through the insertion skill's own stages in one process: the peg's
grasps from the grasp skill (validated), the frames found in the geometry,
generation, the optimizer's checks and the PyBullet trial
(:mod:`aa_core.skills.pairwise.inprocess`). The peg is the same at every
clearance of a (shape, seed), so its grasps are computed once. Prints, per
(shape, clearance), the candidates that passed over those simulated (every
one the optimizer kept), summed over the seeds.
"""
from __future__ import annotations

import logging
import pathlib
import sys
import tempfile

from aa_core.assets.loading import load_asset
from aa_core.assets.pairwise_kinds import PEG_SHAPES, peg_hole
from aa_core.embodiment import CONFIG_DIR, load_embodiment
from aa_core.skills import REGISTRY
from aa_core.skills.pairwise.inprocess import retained_grasps, run_pair_stages

CLEARANCES_MM = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 10.0)
BUDGET = 48


def main(seeds: int, out: pathlib.Path) -> None:
    emb = load_embodiment("franka_panda", CONFIG_DIR)
    skill = REGISTRY["insertion"]
    view, grasp_view = skill.configure(emb), REGISTRY["grasp"].configure(emb)
    log = logging.getLogger("clearance_sweep")
    print(f"{'shape':<9}" + "".join(f"{c:>9g}" for c in CLEARANCES_MM)
          + "   (clearance per side, mm; passed / simulated over the seeds)")
    for shape in PEG_SHAPES:
        cells = []
        grasps = {}
        for c_mm in CLEARANCES_MM:
            passed = simulated = 0
            for seed in range(seeds):
                truth = peg_hole(shape, c_mm / 1000.0, out, seed=seed, grip=shape == "triangle")
                peg, hole = load_asset(str(truth.peg_urdf)), load_asset(str(truth.hole_urdf))
                if seed not in grasps:
                    grasps[seed] = retained_grasps(peg, grasp_view, logger=log)
                _, _, validated = run_pair_stages(skill, view, peg, hole, grasps[seed], BUDGET, BUDGET, seed, log)
                passed += sum(c.validation.passed for c in validated)
                simulated += len(validated)
            cells.append(f"{passed}/{simulated}")
        print(f"{shape:<9}" + "".join(f"{x:>9}" for x in cells), flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3,
         pathlib.Path(sys.argv[2]) if len(sys.argv) > 2 else pathlib.Path(tempfile.mkdtemp(prefix="clearance_")))
