# What the VLM backend (or the offline default) says; "unknown" where it cannot tell.
string phrase
string sentence
string paragraph             # part-aware
string[] major_parts
int32[] described_part_ids   # parallel to part_descriptions
string[] part_descriptions
string[] attribute_names     # parallel to attribute_values: category, material, color, size, function
string[] attribute_values
string[] uncertain_attributes
string backend               # offline | openai:<model> (+offline where it fell back)
uint32 rejected              # VLM answers refused for this asset (malformed or ungrounded)
string[] rejection_reasons
