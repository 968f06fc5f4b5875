# One candidate considered in a rollout episode (aa_core.rollout_types.RolloutAttempt).
# outcome: dropped = skipped because the collection dropped it after repeated failures.

string OUTCOME_SUCCEEDED=succeeded
string OUTCOME_FAILED=failed
string OUTCOME_IK_INFEASIBLE=ik_infeasible
string OUTCOME_PLAN_FAILED=plan_failed
string OUTCOME_DROPPED=dropped

string candidate_id                     # the bank candidate's id (baseline: the sampler's id)
string anchor_id
string outcome                          # one of the OUTCOME_* values
string detail                           # why it was skipped or failed, e.g. object_not_lifted
bool executed                           # the arm moved for it (outcome succeeded or failed)
