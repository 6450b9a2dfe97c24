"""sitl_sim: a bundled PX4 stand-in.

Pure core (no I/O): params (vehicle YAML), physics (UAV + cable + load + ground), inner_loop
(PX4-like attitude/rate control, mixer, thrust curve). Shell: the MAVLink server and CLI.
The physics is written from Newton's laws, independently of companion.model.cargo.
"""

__version__ = "0.1.0"
