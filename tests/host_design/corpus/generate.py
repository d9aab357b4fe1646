"""Generator of the hostile plant-file corpus of the design tool (tests/host_design/corpus).

Each case is a plant file (the paper example with one hostile change, or a file
of its own) and what the command line must answer: the exit code and the exact
line on stderr. ``python tests/host_design/corpus/generate.py`` writes the
files and ``expected.json`` beside this script; tests/host_design/test_corpus.py
checks that the committed corpus is exactly what this script generates and runs
every case. The expected lines are the specification, written here by hand.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
# The paper's Section 6 example (host_design/examples/paper.toml without its
# comments), kept here so that the corpus does not change with the example file.
PAPER = """name = "paper"
note = "hostile-input corpus: the paper's Section 6 example with one change"
epsilon = 0.016
A11 = [[0.001, 0.0], [0.0, -1.2]]
A12 = [[0.37, 0.0], [0.0, 0.0]]
A21 = [[0.0, 0.0], [1.1, 0.0]]
A22 = [[-0.37, 0.0], [-0.37, -4.9]]
B1 = [[0.0], [1.0]]
B2 = [[0.0], [0.0]]
C1s = [[-0.03, 1.9]]
C2s = [[-1.0, 0.0]]
C2f = [[0.0, -1.0]]

[[node]]
name = "ys"
channel = "slow"
first = 0
count = 1

[[node]]
name = "yf"
channel = "fast"
first = 0
count = 1

[[node]]
name = "u"
channel = "input"
first = 0
count = 1

[protocol]
slow = "single"
fast = "single"

[timing]
tau_mati_s = 0.15
tau_miati_s = 0.149
a = 0.5

[gains]
mode = "given"
L1s = [[0.02], [0.0]]
L2s = [[-0.01], [-0.01]]
L1f = [[0.0], [0.18]]
L2f = [[0.0], [0.0]]

[design]
objective = "eps_T"
a_rho_s = 0.14
a_rho_f = 2.5
lambda_s_star = 0.33
lambda_f_star = 0.456
eta_split_s = [0.1, 0.1, 0.5]

[ranges]
x = 4.0
z = 4.0
y_s = 8.0
y_f = 4.0
u = 256.0
"""
BIG = "1" + "0" * 400  # 10**400: an integer no float holds
ALLOWED_TOP = (
    "['A11', 'A12', 'A21', 'A22', 'B1', 'B2', 'C1s', 'C2f', 'C2s', 'design', 'epsilon', "
    "'firmware', 'gains', 'name', 'node', 'note', 'protocol', 'ranges', 'timing', 'x0', 'z0']"
)


def _paper(old: str, new: str) -> str:
    assert PAPER.count(old) == 1, old
    return PAPER.replace(old, new)


def _note_line(line: str) -> str:
    """The paper example with the line of its note replaced by ``line``."""
    start = PAPER.index('note = "')
    end = PAPER.index("\n", start)
    return PAPER[:start] + line + PAPER[end:]


def _note(escaped: str) -> str:
    """The paper example with its note replaced (TOML basic-string escapes allowed)."""
    return _note_line(f'note = "{escaped}"')


E = "host_design: error: "
# file name -> (content, exit code, stderr line without its newline)
CASES: dict[str, tuple[bytes | str, int, str]] = {
    "nested_1000.toml": (
        "epsilon = " + "[" * 1000 + "]" * 1000 + "\n",
        2,
        E + "plant file: nested_1000.toml: nests [ ] or { } 1000 levels deep "
        "(a plant file: at most 8)",
    ),
    "nested_tables_500.toml": (
        "x = " + "{a = " * 500 + "1" + "}" * 500 + "\n",
        2,
        E + "plant file: nested_tables_500.toml: nests [ ] or { } 500 levels deep "
        "(a plant file: at most 8)",
    ),
    "nested_9.toml": (
        "epsilon = " + "[" * 9 + "]" * 9 + "\n",
        2,
        E + "plant file: nested_9.toml: nests [ ] or { } 9 levels deep (a plant file: at most 8)",
    ),
    "brackets_in_strings.toml": (
        _note_line("note = '[[[[[[[[[[ {{{{{{{{{{ ]]]]' # [[[[[[[[[[[[[[ {{{{{{{{{{{").replace(
            "C2f = [[0.0, -1.0]]\n", 'C2f = [[0.0, -1.0]]\nz0 = [0.0, 0.0] # "]]]] [[[[\n'
        ),
        0,
        "",
    ),
    "dotted_key_50000.toml": (
        ".".join(["a"] * 50000) + " = 1\n",
        2,
        E + "plant file: dotted_key_50000.toml: has a dotted key of 50000 parts (a plant file: "
        "at most 8)",
    ),
    "dotted_header_9.toml": (
        "[" + ".".join(["a"] * 9) + "]\nx = 1\n",
        2,
        E + "plant file: dotted_header_9.toml: has a dotted key of 9 parts (a plant file: at "
        "most 8)",
    ),
    "dotted_key_3.toml": (
        _paper("[design]\n", "[design]\nmu_frac.x.y = 1\n"),
        2,
        E + "plant file: design.mu_frac: must be a finite number, got {'x': {'y': 1}}",
    ),
    "epsilon_10_pow_400.toml": (
        _paper("epsilon = 0.016", f"epsilon = {BIG}"),
        2,
        E + "plant file: epsilon: must be a finite number, got <integer of 401 digits> "
        "(beyond the float range)",
    ),
    "epsilon_1e400.toml": (
        _paper("epsilon = 0.016", "epsilon = 1e400"),
        2,
        E + "plant file: epsilon: must be a finite number, got inf",
    ),
    "epsilon_5e-324.toml": (
        _paper("epsilon = 0.016", "epsilon = 5e-324"),
        2,
        E + "plant file: epsilon: 4.94066e-324 is too small: the fast rows are stored divided "
        "by epsilon and A21/epsilon reaches inf (it overflows a double; raise epsilon or "
        "scale the model)",
    ),
    "epsilon_1e-300.toml": (
        _paper("epsilon = 0.016", "epsilon = 1e-300"),
        2,
        E + "plant file: epsilon: 1e-300 is too small: the fast rows are stored divided by "
        "epsilon and A22/epsilon reaches 4.9e+300 (largest configuration coefficient: "
        "magnitude 4.9e+300 does not fit a Q format in int32; raise epsilon or scale the "
        "model)",
    ),
    "epsilon_1e-7.toml": (
        _paper("epsilon = 0.016", "epsilon = 1e-7"),
        2,
        E + "timing.tau_mati_f = epsilon·T* = 4.52e-08 s (epsilon = 1e-07) is below the "
        "firmware's 1 us timer resolution (raise epsilon or the MATI)",
    ),
    "integer_5000_digits.toml": (
        _paper("epsilon = 0.016", "epsilon = " + "9" * 5000),
        2,
        E + "plant file: integer_5000_digits.toml: is not valid TOML (Exceeds the limit (4300 "
        "digits) for integer string conversion: value has 5000 digits)",
    ),
    "matrix_entry_10_pow_400.toml": (
        _paper("A12 = [[0.37, 0.0]", f"A12 = [[{BIG}, 0.0]"),
        2,
        E + "plant file: A12: entry <integer of 401 digits> exceeds 1e+09 in magnitude",
    ),
    "gain_entry_10_pow_400.toml": (
        _paper("L1s = [[0.02], [0.0]]", f"L1s = [[{BIG}], [0.0]]"),
        2,
        E + "plant file: gains.L1s: entry <integer of 401 digits> exceeds 1e+09 in magnitude",
    ),
    "tau_mati_10_pow_400.toml": (
        _paper("tau_mati_s = 0.15", f"tau_mati_s = {BIG}"),
        2,
        E + "plant file: timing.tau_mati_s: must be a finite number, got <integer of 401 "
        "digits> (beyond the float range)",
    ),
    "range_10_pow_400.toml": (
        _paper("u = 256.0", f"u = {BIG}"),
        2,
        E + "plant file: ranges.u: must be a finite number, got <integer of 401 digits> "
        "(beyond the float range)",
    ),
    "eta_split_10_pow_400.toml": (
        _paper("eta_split_s = [0.1, 0.1, 0.5]", f"eta_split_s = [0.1, 0.1, {BIG}]"),
        2,
        E + "plant file: design.eta_split_s: must be a finite number, got <integer of 401 "
        "digits> (beyond the float range)",
    ),
    "x0_10_pow_400.toml": (
        _paper("C2f = [[0.0, -1.0]]\n", f"C2f = [[0.0, -1.0]]\nx0 = [0.0, {BIG}]\n"),
        2,
        E + "plant file: x0: entry <integer of 401 digits> exceeds 1e+09 in magnitude",
    ),
    "note_nul.toml": (
        _note("before\\u0000after"),
        2,
        E + "plant file: note: contains the control character U+0000 at position 6 (only tab "
        "and newline are allowed)",
    ),
    "note_esc.toml": (
        _note("\\u001b[2J\\u001b[31mred"),
        2,
        E + "plant file: note: contains the control character U+001B at position 0 (only tab "
        "and newline are allowed)",
    ),
    "note_bidi_override.toml": (
        _note("safe \\u202Eelif"),
        2,
        E + "plant file: note: contains the control character U+202E at position 5 (only tab "
        "and newline are allowed)",
    ),
    "note_tab_newline.toml": (_note("two\\tcolumns\\nand a second line"), 0, ""),
    "name_with_escape.toml": (
        _paper('name = "paper"', 'name = "pa\\u001bper"'),
        2,
        E + "plant file: name: must be 1..64 characters of [A-Za-z0-9_.-]",
    ),
    "node_name_with_escape.toml": (
        _paper('name = "ys"', 'name = "y\\u001bs"'),
        2,
        E + "plant file: node[0].name: must be 1..32 characters of [A-Za-z0-9_.-], got 'y\\x1bs'",
    ),
    "key_with_escape.toml": (
        '"\\u001b[2J" = 1\n' + PAPER,
        2,
        E + f"plant file: '\\x1b[2J': unknown key (allowed: {ALLOWED_TOP})",
    ),
    "protocol_with_newline.toml": (
        _paper('slow = "single"', 'slow = "single\\nfast"'),
        2,
        E + "plant file: protocol.slow: must be one of ['single', 'round_robin', 'tod'], got "
        "'single\\nfast'",
    ),
    "not_utf8.toml": (
        b'epsilon = 0.1\nnote = "\xff\xfe"\n',
        2,
        E + "plant file: not_utf8.toml: is not UTF-8 text",
    ),
    "empty.toml": ("", 2, E + "plant file: epsilon: missing"),
    "matrix_as_number.toml": (
        _paper("A11 = [[0.001, 0.0], [0.0, -1.2]]", "A11 = 3"),
        2,
        E + "plant file: A11: must be a non-empty list of rows (list of lists)",
    ),
}


def expected() -> dict[str, dict[str, object]]:
    """The manifest: per file, the exit code and the exact stderr (with its newline)."""
    return {
        name: {"exit": code, "stderr": line + "\n" if line else ""}
        for name, (_, code, line) in CASES.items()
    }


def files() -> dict[str, bytes]:
    """Every file of the corpus (the plant files and expected.json), as bytes."""
    out = {
        name: content.encode("utf-8") if isinstance(content, str) else content
        for name, (content, _, _) in CASES.items()
    }
    out["expected.json"] = (json.dumps(expected(), indent=2, ensure_ascii=False) + "\n").encode()
    return out


def main() -> int:
    for name, data in files().items():
        (HERE / name).write_bytes(data)
    print(f"wrote {len(CASES)} plant files and expected.json into {HERE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
