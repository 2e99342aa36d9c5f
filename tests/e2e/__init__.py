"""End to end: whole missions with the real plant, autopilots and mission.py over real sockets."""
