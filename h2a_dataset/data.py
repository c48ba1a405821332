"""Loading: a thin wrapper over `datasets.load_dataset` that accepts a folder, a Hub id or
the default ./h2a, and returns the DatasetDict of one config."""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["load_dataset", "DEFAULT_DIR"]

DEFAULT_DIR = "h2a"


def load_dataset(path: str | os.PathLike = DEFAULT_DIR, config: str = "all", split: str | None = None, **kwargs):
    """`datasets.load_dataset` on an h2a folder or Hub id ("<org>/h2a"), config "all" by default.

    A local folder wins over a Hub id of the same name, as in `datasets` itself. A missing
    folder with no '/' in the name gets a clear error instead of a Hub lookup.
    """
    import datasets

    p = Path(path)
    if p.is_dir():
        if not (p / "README.md").exists():
            raise FileNotFoundError(f"{p} has no README.md dataset card: is the generation finished? "
                                    f"Run `h2a generate --out {p}` again to resume it")
        target = str(p)
    elif "/" in str(path) and not str(path).startswith((".", "/")):
        target = str(path)  # a Hub id
    else:
        raise FileNotFoundError(f"no dataset folder at {p.resolve()}; generate one with `h2a generate --out {p}` "
                                "or pass a Hub id such as '<org>/h2a'")
    return datasets.load_dataset(target, config, split=split, **kwargs)
