# A functional zone of a room-scale scene (cooking, cleaning, storage ...) and the scene objects in it.
string name
string[] objects
