"""The scenarios shipped with flexform, by name: the TOML files beside this module.

They install with the package, so ``flexform.load_scenario("paper-scenario1-delta")``
and ``flexform sim paper-scenario1-delta`` work outside a checkout too.
"""

from __future__ import annotations

from pathlib import Path

#: the folder of the shipped scenario files
FOLDER = Path(__file__).resolve().parent


def shipped_names() -> list[str]:
    """Names of the shipped scenarios (their file names without ``.toml``)."""
    return sorted(p.stem for p in FOLDER.glob("*.toml"))


def resolve(source: str | Path) -> Path:
    """The file of ``source``: a path as given when it exists, else the shipped
    scenario of that name (``paper-scenario1-delta`` or ``paper-scenario1-delta.toml``);
    a path that is neither comes back as it is (reading it then fails in one line)."""
    path = Path(source)
    if path.exists() or len(path.parts) != 1:
        return path
    shipped = FOLDER / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    return shipped if shipped.is_file() else path


def header_comment(path: str | Path) -> str:
    """The comment block at the top of a scenario file (why its values are what
    they are), as one line."""
    lines = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    return " ".join(" ".join(lines).split())
