string KIND_ROTATIONAL=rotational
string KIND_REFLECTIVE=reflective
string kind
geometry_msgs/Point point    # on the axis / plane
geometry_msgs/Vector3 axis   # rotation axis / plane normal
uint32 order                 # rotational: n (0 = continuous); reflective: 0
float64 residual             # fraction of the bounding-box diagonal
int32 part_id                # -1: the whole asset
