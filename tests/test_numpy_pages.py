"""numpy's large arrays in small pages in our own processes (issue 10): on the virtual
machines measured, the first touch of memory in transparent huge pages costs about 9 ms
per MB, and numpy asks for them (madvise) for every array of 4 MB and more. The 30 x 30
grid's extraction of the mesh took 4.9 s with them, 2.3 s without."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
THP = Path("/sys/kernel/mm/transparent_hugepage/enabled")

# a fresh 64 MB array, touched; then how much of its mapping is in huge pages (smaps)
PROBE = """
import json, sys
{before}
import numpy as np
{after}
a = np.ones(8 << 20)
start = a.__array_interface__["data"][0]
end = start + a.nbytes
huge, inside = 0, False  # over the mappings the array spans (numpy's madvise splits its mapping in two)
for line in open("/proc/self/smaps"):
    head = line.split()
    if "-" in head[0] and not head[0].endswith(":"):
        lo, hi = (int(x, 16) for x in head[0].split("-"))
        inside = lo < end and start < hi
    elif inside and head[0] == "AnonHugePages:":
        huge += int(head[1])
print(json.dumps({{"huge_kb": huge}}))
"""


def _probe(before: str = "", after: str = "", env: dict | None = None) -> int:
    code = PROBE.format(before=before, after=after)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT,
                         env={**{k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}, **(env or {})})
    return json.loads(out.stdout)["huge_kb"]


def _huge_pages_given() -> bool:
    """Whether numpy's advice decides here: the kernel gives huge pages where asked
    (madvise mode; under "always" every large mapping gets them, asked or not)."""
    return THP.exists() and "[madvise]" in THP.read_text() and _probe() > 0


def test_small_numpy_pages_sets_the_switch_for_children_and_leaves_the_users_alone(monkeypatch):
    from mesher.resources import NUMPY_HUGE_PAGES, small_numpy_pages

    monkeypatch.delenv(NUMPY_HUGE_PAGES, raising=False)
    small_numpy_pages()
    assert os.environ[NUMPY_HUGE_PAGES] == "0"
    monkeypatch.setenv(NUMPY_HUGE_PAGES, "1")  # the user's own choice
    small_numpy_pages()
    assert os.environ[NUMPY_HUGE_PAGES] == "1"


@pytest.mark.skipif(not _huge_pages_given(), reason="transparent huge pages are not given on request here (madvise mode)")
def test_numpy_arrays_are_in_small_pages_whether_numpy_was_loaded_before_or_after():
    assert _probe() > 0  # numpy's default here
    switch = "from mesher.resources import small_numpy_pages; small_numpy_pages()"
    assert _probe(before=switch) == 0  # numpy imported after: its own switch from the environment
    assert _probe(after=switch) == 0  # numpy loaded first: switched off in place
    assert _probe(before=switch, env={"NUMPY_MADVISE_HUGEPAGE": "1"}) > 0  # the user's choice stands


def test_the_commands_process_has_numpy_in_small_pages():
    """`shipcad validate` in this interpreter (numpy loaded on the way), then numpy's own
    switch read back: off, as the command set it on entry."""
    code = ("from shipcad.cli import main\n"
            f"code = main(['validate', {str(ROOT / 'fixtures' / 'deck_panel.json')!r}])\n"
            "from numpy._core.multiarray import _set_madvise_hugepage as switch\n"
            "print(code, switch(False))\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, check=True)
    assert out.stdout.split()[-2:] == ["0", "False"]
