"""FreeCAD (freecadcmd, Debian's freecad-python3) opens our BREP as a valid shape."""
import shutil
import subprocess

import pytest

from conftest import square_panel
from shipcad.api import repair_file


@pytest.mark.skipif(shutil.which("freecadcmd") is None, reason="freecadcmd is not installed")
def test_freecad_opens_the_brep_as_valid(tmp_path, write_doc):
    repaired = repair_file(write_doc(square_panel()), tmp_path / "out")
    script = tmp_path / "open.py"
    script.write_text(
        "import Part\n"
        "s = Part.Shape()\n"
        f"s.read({str(tmp_path / 'out' / 'geometry.brep')!r})\n"
        "print('RESULT', len(s.Faces), len(s.Edges), s.isValid())\n"
    )
    result = subprocess.run(["freecadcmd", str(script)], capture_output=True, text=True, timeout=300)
    line = next((l for l in result.stdout.splitlines() if l.startswith("RESULT")), None)
    assert line is not None, result.stdout + result.stderr
    _, faces, edges, valid = line.split()
    assert int(faces) == len(repaired.manifest.faces)
    assert int(edges) == len(repaired.manifest.edges)
    assert valid == "True"
