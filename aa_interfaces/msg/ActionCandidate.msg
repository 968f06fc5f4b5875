# a = (s, o(h), h, phi(h), x, theta, tau, v, d)

# Funnel stage the candidate reached.
uint8 STAGE_GENERATED=0
uint8 STAGE_GEOMETRY_FEASIBLE=1
uint8 STAGE_IK_FEASIBLE=2
uint8 STAGE_PHYSICS_VALIDATED=3
uint8 STAGE_RETAINED=4

string candidate_id
string skill                # s: grasp, dex_grasp, bi_grasp, bi_dex_grasp, articulation,
                            #    insertion, hanging, deformable, navigation
string sub_skill            # atomic sub-skill: open, push, fold, peg-in-hole, approach ...
string object_id            # o(h)
string anchor_id            # h
string affordance           # phi(h)
CandidateTarget target      # x
CandidateParams params      # theta
Trajectory trajectory       # tau
Validation validation       # v
Diversity diversity         # d
float64 score               # quality used for ranking (higher is better)
uint8 stage
