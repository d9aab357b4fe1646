"""The plant: reading and validating a plant file (the first step of the pipeline).

reading.py reads an input file within limits (also design.json, for outputs/schema.py),
plant_file.py a plant file's TOML, limits.py the firmware's capacities from spo.h, and
plant.py validates all of it into one :class:`~host_design.plant.plant.Plant`.
Imports nothing of the tool above it (only host_design.errors and host_design.numerics).
"""
