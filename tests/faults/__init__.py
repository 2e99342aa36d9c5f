"""Faults and security: bad input, lost links, dead processes, fuzzing, signing, intruders."""
