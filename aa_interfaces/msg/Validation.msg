# v: how the candidate was checked and what was measured.

bool simulated                    # true once a physics validator has run it
bool passed
string failure_reason             # "" when passed; e.g. collision_pregrasp, no_contact, dropped
string validator                  # validator instance that produced the verdict
string embodiment
string protocol                   # e.g. floating_gripper_lift
Metric[] metrics                  # lift, slip, penetration ...
uint32 perturbations_tried
uint32 perturbations_passed
