"""The layering of DESIGN.md: h2a_dataset never imports the generator or Blender, and only
generator/blender_scene.py talks to bpy (others import it lazily for versions or the guard)."""
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMPORT = re.compile(r"^\s*(from|import)\s+(generator|bpy|mathutils)\b", re.M)


def test_h2a_dataset_imports_neither_generator_nor_bpy():
    offenders = [f"{p.relative_to(ROOT)}: {m.group(0).strip()}"
                 for p in (ROOT / "h2a_dataset").rglob("*.py") for m in IMPORT.finditer(p.read_text())]
    assert not offenders, offenders


def test_importing_the_user_package_loads_no_blender():
    code = ("import sys, h2a_dataset, h2a_dataset.data, h2a_dataset.scoring, h2a_dataset.train, "
            "h2a_dataset.augment, h2a_dataset.motion, h2a_dataset.validate, h2a_dataset.export; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('bpy', 'generator')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_the_scan_catches_an_offender():
    assert IMPORT.search("    from generator.plan import plan_frames\n")
    assert IMPORT.search("import bpy\n")
