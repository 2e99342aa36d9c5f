"""MAVLink and Zenoh protocols: the real processes' GCS and plant links, codecs, interop."""
