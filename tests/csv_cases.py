"""Bad durations CSVs and the exact message each must give, shared by test_dataset and test_cli_data."""

from __future__ import annotations

HEADER = "subject,trial,step,bolts,duration"
GOOD = f"{HEADER}\nA,1,1,1,3.5\nA,1,2,2,5.0\n"
NEED = "subject,trial,step,bolts,duration"

# (file content, expected message with {p} for the path). Line 4 is the first row after GOOD.
BAD_CASES: dict[str, tuple[str | bytes, str]] = {
    "empty file": ("", "{p}:1: empty file (the first line must be the header " + NEED + ")"),
    "blank file": ("\n  \n\n", "{p}:1: empty file (the first line must be the header " + NEED + ")"),
    "missing column": (
        "subject,trial,step,duration\nA,1,1,3\n",
        "{p}:1: missing column(s) bolts (got header subject,trial,step,duration; it must have " + NEED + ")",
    ),
    "two missing columns": (
        "subject,step,bolts\nA,1,1\n",
        "{p}:1: missing column(s) trial, duration (got header subject,step,bolts; it must have " + NEED + ")",
    ),
    "column twice": (
        f"{HEADER},note,note\nA,1,1,1,3,x,y\n",
        "{p}:1:7: column 'note' appears twice in the header (also column 6); rename or remove one",
    ),
    "header only": (f"{HEADER}\n", "{p}:2: no data rows after the header; add rows of " + NEED),
    "too few fields": (
        GOOD + "A,2,1,3\n",
        "{p}:4:5: 4 fields, the header has 5 (column duration is missing); give every row one value per header column",
    ),
    "too many fields": (
        GOOD + "A,2,1,3,7.0,extra\n",
        "{p}:4:6: 6 fields, the header has 5; remove the extra fields or name them in the header",
    ),
    "non-numeric duration": (GOOD + "A,2,1,3,fast\n", "{p}:4:5: column duration: not a number (got 'fast')"),
    "non-numeric bolts": (GOOD + "A,2,1,three,7\n", "{p}:4:4: column bolts: not a number (got 'three')"),
    "underscore number": (GOOD + "A,2,1,3,1_000\n", "{p}:4:5: column duration: not a number (got '1_000')"),
    "empty duration": (GOOD + "A,2,1,3,\n", "{p}:4:5: column duration: empty value; a number is needed"),
    "negative duration": (GOOD + "A,2,1,3,-1.5\n", "{p}:4:5: column duration: must be ≥ 0 (got '-1.5')"),
    "nan duration": (GOOD + "A,2,1,3,nan\n", "{p}:4:5: column duration: must be a finite number (got 'nan')"),
    "inf duration": (GOOD + "A,2,1,3,inf\n", "{p}:4:5: column duration: must be a finite number (got 'inf')"),
    "overflowing duration": (
        GOOD + "A,2,1,3,1e400\n",
        "{p}:4:5: column duration: must be a finite number (got '1e400')",
    ),
    "negative bolts": (GOOD + "A,2,1,-2,7\n", "{p}:4:4: column bolts: must be ≥ 0 (got '-2')"),
    "fractional trial": (GOOD + "A,1.5,1,3,7\n", "{p}:4:2: column trial: must be a whole number (got '1.5')"),
    "non-numeric step": (GOOD + "A,2,x,3,7\n", "{p}:4:3: column step: not a number (got 'x')"),
    "empty subject": (GOOD + " ,2,1,3,7\n", "{p}:4:1: column subject: empty subject id; give every row a subject"),
    "duplicate row": (
        GOOD + "A,2,1,3,7\nA,1,2,4,9\n",
        "{p}:5:3: column step: subject A trial 1 step 2 appears twice (first at line 3); "
        "each (subject, trial, step) must be unique",
    ),
    "one distinct bolt count": (
        GOOD + "B,1,1,2,4\nB,1,2,2,5\nB,2,1,2,4.5\n",
        "{p}:4:4: column bolts: subject B has only 1 distinct bolt count (2) in its 3 row(s); its line cannot be "
        "fitted, so each subject needs at least 2 (add steps with other bolt counts or remove the subject)",
    ),
    "one row subject": (
        GOOD + "B,1,1,2.5,4\n",
        "{p}:4:4: column bolts: subject B has only 1 distinct bolt count (2.5) in its 1 row(s); its line cannot be "
        "fitted, so each subject needs at least 2 (add steps with other bolt counts or remove the subject)",
    ),
    "line numbers count blank lines": (
        f"{HEADER}\n\nA,1,1,1,3.5\n\n\nA,1,2,2,bad\n",
        "{p}:6:5: column duration: not a number (got 'bad')",
    ),
    "line numbers count quoted newlines": (
        f"{HEADER},note\nA,1,1,1,3.5,\"two\nlines\"\nA,1,2,2,bad,x\n",
        "{p}:4:5: column duration: not a number (got 'bad')",
    ),
    "not utf-8": (f"{HEADER}\nA,1,1,1,3\n".encode() + b"\xff,1,2,2,4\n", "{p}:3: not UTF-8 text (invalid start byte "
                  "at byte 44); save it as UTF-8"),
    # hostile inputs (issue 10): ids that numpy would merge, trial numbers that overflow int64
    "NUL in a subject id": (
        GOOD + "A\0,2,1,3,7\n",
        "{p}:4:1: column subject: subject id 'A\\x00' contains the control character U+0000; use printable text",
    ),
    "control character in a subject id": (
        GOOD + "B\x07,1,1,1,3\nB\x07,1,2,2,4\n",
        "{p}:4:1: column subject: subject id 'B\\x07' contains the control character U+0007; use printable text",
    ),
    "20-digit trial": (
        GOOD + "A,99999999999999999999,1,3,7\n",
        "{p}:4:2: column trial: must be a whole number of magnitude ≤ 2^53 = 9007199254740992 "
        "(got '99999999999999999999')",
    ),
    "1e300 trial": (
        GOOD + "A,1e300,1,3,7\n",
        "{p}:4:2: column trial: must be a whole number of magnitude ≤ 2^53 = 9007199254740992 (got '1e300')",
    ),
    "huge step": (
        GOOD + "A,2,-1e19,3,7\n",
        "{p}:4:3: column step: must be a whole number of magnitude ≤ 2^53 = 9007199254740992 (got '-1e19')",
    ),
}  # fmt: skip
