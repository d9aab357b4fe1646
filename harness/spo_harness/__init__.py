"""Analysis side of the spo harness: traces, LCM logs, reference solution, figures.

design.json is read through host_design.schema (:func:`load_design`,
:func:`read_certificate`); the generated LCM types through :func:`import_types`.
The command-line tools are ``spo-harness-demo`` (``python -m spo_harness.demo``)
and ``spo-harness-live`` (``python -m spo_harness.live``).
"""

from .certified import Certificate, case_coverage, check_diss, read_certificate
from .design import Design, load_design
from .paths import HarnessToolError, import_types

__all__ = [
    "Certificate",
    "Design",
    "HarnessToolError",
    "case_coverage",
    "check_diss",
    "import_types",
    "load_design",
    "read_certificate",
]
