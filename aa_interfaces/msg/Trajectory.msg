# tau: the candidate's trajectory template.

string family                     # e.g. approach-close-retreat, pull-arc, fold
Waypoint[] waypoints
