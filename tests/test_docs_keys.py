"""docs/config.md names every config key, and only sections that exist: its table is the reference a
user reads, so a key added to the defaults without a word there, or a section renamed, fails here."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def rows():
    """{section: the row's text} of the table of docs/config.md."""
    out = {}
    for line in (ROOT / "docs" / "config.md").read_text().splitlines():
        m = re.match(r"\| `(\w+)` \| (.*) \|$", line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


def test_every_config_key_is_in_its_section_s_row(default_cfg):
    table = rows()
    assert set(table) == set(default_cfg), "sections of docs/config.md against the config's"
    missing = [f"{section}.{key}" for section, values in default_cfg.items() if isinstance(values, dict)
               for key in values if f"`{key}`" not in table[section] and f"`{key}." not in table[section]]
    assert not missing, f"config keys docs/config.md does not name: {missing}"
