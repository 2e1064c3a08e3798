"""The scenario format as declared: the keys it accepts are the keys
scenarios/README.md documents, and robot ids may be TOML integers."""

from __future__ import annotations

import re
from pathlib import Path

from flexform.scenarios import ScenarioTable, load_scenario
from flexform.schema import table_keys

ROOT = Path(__file__).resolve().parents[1]


def test_robot_ids_may_be_toml_integers(tmp_path):
    """``id = 1``, ``leader = 1`` ... read as the text "1": the same scenario."""
    text = (ROOT / "scenarios" / "paper-scenario1-delta.toml").read_text(encoding="utf-8")
    numbered = re.sub(r'(id|leader|follows|robot|target) = "(\d+)"', r"\1 = \2", text)
    assert numbered != text and 'leader = "' not in numbered
    path = tmp_path / "numbered.toml"
    path.write_text(numbered, encoding="utf-8")
    by_number, by_text = load_scenario(path), load_scenario("paper-scenario1-delta")
    assert by_number.replace(path=by_text.path) == by_text


def _readme_keys() -> dict[str, set[str]]:
    """The keys scenarios/README.md documents, by table: a heading names a table
    (its first `code`, brackets stripped; a tagged kind adds '(kind = "x")'), and
    the first column of its key tables names keys; a table's own subtables count
    as its keys."""
    keys: dict[str, set[str]] = {}
    table = None
    for line in (ROOT / "scenarios" / "README.md").read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            code = re.search(r"`([^`]+)`", line)
            kind = re.search(r'\((\w+ = "[\w-]+")\)', line)
            table = "" if line.strip("# ") == "Top level" else \
                None if code is None else code[1].strip("[]") + (f" ({kind[1]})" if kind else "")
            if table is not None:
                keys.setdefault(table, set())
        elif table is not None and line.startswith("| `"):
            keys[table] |= set(re.findall(r"`(\w+)`", line.split("|")[1]))
    for name in list(keys):
        parent, _, child = name.split(" (")[0].rpartition(".")
        if child and parent in keys:
            keys[parent].add(child)
    return keys


def test_the_readme_documents_every_key_the_format_accepts():
    accepted = {table: set(k) for table, k in table_keys(ScenarioTable).items()}
    documented = _readme_keys()
    assert set(documented) >= set(accepted), set(accepted) - set(documented)
    for table, k in accepted.items():
        assert documented[table] == k, (table, k ^ documented[table])
