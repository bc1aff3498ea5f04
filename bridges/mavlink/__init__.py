"""MAVLink bridge: a PPC node for an ArduPilot/PX4 rover and a simulated Rover autopilot plant.

* :mod:`bridges.mavlink.protocol` - pure encoding/decoding rules (no sockets);
* :mod:`bridges.mavlink.link` - pymavlink connections, MAVLink 2 signing, non-blocking receive;
* :mod:`bridges.mavlink.autopilot` - ArduPilot Rover GUIDED behaviour, emulated;
* :mod:`bridges.mavlink.plant` - ``ppc plant mavlink``: one emulated autopilot per rover;
* :mod:`bridges.mavlink.node` - the node: the controller of one follower, its two threads;
* :mod:`bridges.mavlink.node_cli` - ``ppc node mavlink``: its arguments and process set-up.

MAVLink 2 is selected here, before any submodule imports pymavlink (signing needs it).
"""

import os

os.environ.setdefault("MAVLINK20", "1")
