"""Our plant as the physics of a real PX4 SITL (PX4's simulator_mavlink contract): sensors,
actuator mapping, the lockstep bridge, the PX4 process and the `sitl-sim --px4` command."""
