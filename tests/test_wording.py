"""The project speaks of the product, not of how the work on it was organised.

A reader knows dates, commits and versions; the numbers of work sessions or of tracker issues mean nothing to
them. Each group of files is its own case, and a failure names every offending file and line.
"""

from __future__ import annotations

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

# Built from pieces, so that this file's own text matches none of them.
_SESSION, _ISSUE = "ses" + "sion", "iss" + "ue"
WORK_WORDS = [
    re.compile(rf"\b{_SESSION}s?[ -]\d", re.IGNORECASE),  # "<word> 28", "<word>s 23 and 24", "<word>-28 defaults"
    re.compile(rf"\b{_ISSUE}s? #?\d+", re.IGNORECASE),  # "<word> 28's goal", "(<word>s 28, 29)"
    re.compile(rf"\b{_ISSUE}-\d", re.IGNORECASE),
]

GROUPS = {
    "readme": lambda: [ROOT / "README.md"],
    "docs": lambda: sorted((ROOT / "docs").glob("*.md")),
    "results": lambda: [ROOT / "benchmarks" / "RESULTS.md"],
    "python": lambda: sorted(
        path for folder in ("quadsim_jax", "train", "benchmarks", "tests") for path in (ROOT / folder).rglob("*.py")
    ),
}


def offending_lines(paths: list[pathlib.Path]) -> list[str]:
    """`file:line: text` for every line of `paths` that holds a work-organisation word."""
    found = []
    for path in paths:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            if any(pattern.search(line) for pattern in WORK_WORDS):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    return found


def test_the_patterns_catch_work_words_and_spare_code_names():
    words = [f"{_SESSION} 28", f"{_SESSION}s 23 and 24", f"the {_SESSION}-28 defaults", f"{_ISSUE} 28's goal"]
    words += [f"({_ISSUE}s 28, 29)", f"{_ISSUE}-16", f"{_SESSION.upper()} 1"]
    code = ["onnxruntime.InferenceSession(path)", "onnxruntime.SessionOptions()", "distributed.session(args)"]
    code += ["runs/bench-s4-review", f"a multi-process {_SESSION} runs", f"this {_ISSUE} of the paper"]
    assert [w for w in words if not any(p.search(w) for p in WORK_WORDS)] == []
    assert [c for c in code if any(p.search(c) for p in WORK_WORDS)] == []


@pytest.mark.parametrize("group", list(GROUPS))
def test_no_work_organisation_words(group):
    paths = GROUPS[group]()
    assert paths, f"no files in group {group}"
    found = offending_lines(paths)
    for line in found:
        print(line)
    assert not found, f"{len(found)} lines name work sessions or issues:\n" + "\n".join(found)
