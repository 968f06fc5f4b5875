uint32 generated
uint32 geometry_feasible
uint32 ik_feasible          # IK / trajectory feasible (equals geometry_feasible for floating end effectors)
uint32 physics_validated
uint32 retained
