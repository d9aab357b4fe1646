"""The result of a design and everything written from it.

result.py assembles the frozen :class:`~host_design.outputs.result.Design`; output.py
serialises it (design.json, report.md), codegen.py writes the firmware configuration,
modelgen.py the harness's spo_model.h, files.py the output directory (all or nothing);
schema.py is design.json's schema and its one reader (the harness reads design.json
through it, and through host_design.errors, only).
"""
