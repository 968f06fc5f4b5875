# A revolute or prismatic joint of an articulated asset, at its initial state, in the asset frame:
# the tuple J = (joint, type, world axis, pivot, q_min, q_max, parent body, child body).

string name
string type                 # revolute | prismatic
geometry_msgs/Vector3 axis  # unit joint axis
geometry_msgs/Point pivot   # the joint frame's origin, on the axis
float64 lower               # rad (revolute) or m (prismatic)
float64 upper
string parent               # link names
string child
float64 q0                  # initial position
float64 open_direction      # +1 or -1: the sign of (open limit - q0)
string[] moving             # the child link and every link below it
