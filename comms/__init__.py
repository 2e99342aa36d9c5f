"""Transport between the processes, and the data that crosses it.

- :mod:`comms.hil`: the plant <-> autopilot MAVLink messages (sensors, actuators, clock);
- :mod:`comms.plant_link`: that link's sockets (UDP, or Unix datagrams on one host);
- :mod:`comms.busy_wait`: the busy-wait budgets and the yielding polls before a blocking wait;
- :mod:`comms.safety_text`: the plant's separation reports as STATUSTEXT texts;
- :mod:`comms.navlink`: the navigation sensors' messages of ``navigation: ins``;
- :mod:`comms.mavframe`, :mod:`comms.mavudp`: MAVLink 2 framing and UDP helpers, signing;
- :mod:`comms.ports`: the contract's default ports (plant, GCS, Zenoh) per vehicle;
- :mod:`comms.flight_modes`: the vehicle's MAVLink identity and its flight modes (PX4's encoding);
- :mod:`comms.mission_item`: mission items (frames, scaling, encode/decode, checks), shared by
  the autopilot's mission store, the GCS client and the waypoint files;
- the vehicle's side of the acoustic link: :mod:`comms.modem` (it hands its packet over at its
  slot and takes the deliveries), :mod:`comms.schedule` (TDMA and ALOHA channel access),
  :mod:`comms.payload` (the packet: sequence, send time, the one number; the delivery records,
  the linkage row and the preflight plan), :mod:`comms.bus` (Zenoh);
- the simulated world's side: :mod:`comms.medium` (every packet's fate at every receiver, from
  the true positions), with :mod:`comms.link_model` (loss, delay, range) and
  :mod:`comms.acoustic` (the link budget, the receiver's half-duplex and collisions);
  :mod:`comms.memory_network` (the in-process stand-in for Zenoh and the plant's medium relay);
- :mod:`comms.zenoh_auth` (mutual TLS and the ACL: only the fleet may speak) and
  :mod:`comms.credentials` (``python -m comms.credentials DIR``: the fleet's certificates);
- :mod:`comms.config` (the scenario's ``comms`` section, ``ConfigError``).

May import: :mod:`geometry` (the ground floor), pymavlink, zenoh, numpy; nothing of scenario,
plant_sim, autopilot, gcs_tools or bench.
"""
