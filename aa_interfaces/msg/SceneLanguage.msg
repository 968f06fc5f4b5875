# What the VLM backend (or the offline default) says about a room-scale scene (aa_core/grounding/scene_language.py).
# Every object named is a scene object of the asset (its anchor's label). room_type is "" for any other asset.
string room_type                 # kitchen, ... or unknown
SceneZone[] zones
string[] relation_subjects       # parallel to relations and relation_objects: subject, relation, object
string[] relations               # above, below, next to, in front of, behind, on, near, across from
string[] relation_objects
string navigation                # how the free floor is laid out: its regions and how they connect
string[] region_objects          # parallel to region_descriptions: where a base stands to act on the object
string[] region_descriptions
string backend                   # offline | openai:<model> (+offline where it fell back)
uint32 rejected
string[] rejection_reasons
