"""Analysis side of the spo harness: traces, LCM logs, reference solution, figures."""
