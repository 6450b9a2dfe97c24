"""The mission: its typed schema (`schema`), the YAML loader that fills it (`load`, the entry
points, with `yaml_nodes`, `vehicle`, `phases` and `sections`, the other sections) and nothing
else. Core: no asyncio, sockets, pymavlink or printing; the only I/O is reading the mission file
and the vehicle file it names."""
