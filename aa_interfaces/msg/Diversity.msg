# d: diversity descriptors used for clustering and augmentation bookkeeping.

string SOURCE_ORIGINAL=original
string SOURCE_PERTURBATION=perturbation
string SOURCE_SYMMETRY=symmetry

geometry_msgs/Vector3 approach_direction   # unit vector in the asset frame
string contact_mode                        # e.g. antipodal, pinch, wrap
string trajectory_family
string source
string parent_id                           # candidate this one was derived from, "" for originals
int32 cluster_id                           # -1 until clustered
