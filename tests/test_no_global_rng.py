"""Every random draw must come from a generator passed in or seeded explicitly."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = {"default_rng", "Generator", "SeedSequence", "PCG64", "BitGenerator", "Philox", "SFC64", "MT19937"}
PATTERNS = [
    re.compile(r"\bnp\.random\.(\w+)\s*\("),
    re.compile(r"\bnumpy\.random\.(\w+)\s*\("),
]
BANNED_IMPORT = re.compile(r"^\s*(import random\b|from random import)", re.M)
TORCH_GLOBAL = re.compile(r"\btorch\.(rand|randn|randint|randperm|normal|bernoulli)\s*\((?P<rest>.*)$", re.M)


def _sources():
    for pkg in ("generator", "h2a_dataset"):
        yield from (ROOT / pkg).rglob("*.py")


def test_no_unseeded_randomness_in_the_packages():
    offenders = []
    for path in _sources():
        text = path.read_text()
        for pat in PATTERNS:
            for m in pat.finditer(text):
                if m.group(1) not in ALLOWED:
                    offenders.append(f"{path.relative_to(ROOT)}: np.random.{m.group(1)}")
        if BANNED_IMPORT.search(text):
            offenders.append(f"{path.relative_to(ROOT)}: imports the global 'random' module")
        for m in TORCH_GLOBAL.finditer(text):
            if "generator=" in m.group("rest"):
                continue
            offenders.append(f"{path.relative_to(ROOT)}: torch.{m.group(1)} without generator=")
    assert not offenders, "unseeded randomness:\n" + "\n".join(offenders)


def test_the_ban_catches_an_offender(tmp_path):
    sample = "import numpy as np\nx = np.random.rand(3)\n"
    assert any(m.group(1) not in ALLOWED for m in PATTERNS[0].finditer(sample))
    assert BANNED_IMPORT.search("import random\n")
    assert [m for m in TORCH_GLOBAL.finditer("x = torch.randn(3, 4)\n") if "generator=" not in m.group("rest")]
    assert not [m for m in TORCH_GLOBAL.finditer("x = torch.randperm(a.numel(), generator=g)\n")
                if "generator=" not in m.group("rest")]
