"""control/README.md's figure tables are what the code computes (control.readme_tables)."""

from __future__ import annotations

import re

import pytest
from pzdrig.control.readme_regions import find_regions, replace_regions
from pzdrig.control.readme_tables import (
    README,
    TABLES,
    TOP_README,
    main,
    regions_of,
    render_all,
    stale_regions,
)

#: the hand-written tables of the README (choices and timings, not figures the code computes)
HAND_WRITTEN_TABLE_HEADERS = {
    "| module | what |",
    "| parameter | value | reason |",
    "| | ideal damper | model in the loop (`identify.kernels.step`) |",
}


def test_readme_tables_are_what_the_code_computes() -> None:
    """Fits the sample_logs exports and runs every table's simulations (about 10-15 s warm); the
    top-level README's copies of some regions too."""
    tables = render_all()
    stale = stale_regions(README, tables)
    top = regions_of(TOP_README, tables)
    stale |= stale_regions(TOP_README, top)
    assert not stale, (
        "control/README.md or README.md is stale; run `python -m pzdrig.control.readme_tables --write`:\n"
        + "".join(stale.values())
    )
    assert "closed-loop-gap-tanh" in top  # the top-level README's closed-loop table is a generated copy


def test_every_figure_table_is_generated() -> None:
    """A table outside the generated regions must be one of the hand-written ones."""
    text = README.read_text()
    outside = re.sub(r"<!-- generated: [\w.-]+ -->\n.*?<!-- end generated -->", "", text, flags=re.S)
    lines = [""] + outside.splitlines() + [""]
    headers = {
        line
        for prev, line, nxt in zip(lines, lines[1:], lines[2:], strict=False)
        if line.startswith("|") and not prev.startswith("|") and nxt.startswith("|---")
    }
    assert headers == HAND_WRITTEN_TABLE_HEADERS
    assert set(find_regions(text)) == set(TABLES)


def test_regions_are_rewritten_whole_and_checked() -> None:
    text = "intro\n<!-- generated: a -->\nold a\n<!-- end generated -->\nmid\n<!-- generated: b -->\n<!-- end generated -->\n"
    assert find_regions(text) == {"a": "old a\n", "b": ""}
    new = replace_regions(text, {"a": "| x |\n|---|\n", "b": "B"})
    assert new == (
        "intro\n<!-- generated: a -->\n| x |\n|---|\n<!-- end generated -->\nmid\n"
        "<!-- generated: b -->\nB\n<!-- end generated -->\n"
    )
    assert replace_regions(new, {"a": "| x |\n|---|\n", "b": "B\n"}) == new  # idempotent
    with pytest.raises(ValueError, match=r"missing in the file \['c'\]"):
        replace_regions(text, {"a": "", "b": "", "c": ""})
    with pytest.raises(ValueError, match=r"unknown to the generator \['b'\]"):
        replace_regions(text, {"a": ""})
    with pytest.raises(ValueError, match="lack"):
        find_regions("<!-- generated: a -->\nno end\n")
    with pytest.raises(ValueError, match="twice"):
        find_regions(text + text)


def test_check_reports_a_stale_table(tmp_path, capsys, monkeypatch) -> None:
    """--check exits 1 naming the region whose body differs, --write makes it current (cheap tables)."""
    import pzdrig.control.readme_tables as rt

    tables = {"one": "| a | b |\n|---|---|\n| 1 | 2 |\n"}
    monkeypatch.setattr(rt, "render_all", lambda *_a, **_k: dict(tables))
    readme = tmp_path / "README.md"
    readme.write_text("x\n<!-- generated: one -->\n| a | b |\n|---|---|\n| 1 | 3 |\n<!-- end generated -->\n")
    assert main(["--readme", str(readme), "--check"]) == 1
    out = capsys.readouterr().out
    assert "-| 1 | 3 |" in out and "+| 1 | 2 |" in out and "['one']" in out
    assert main(["--readme", str(readme), "--write"]) == 0
    assert main(["--readme", str(readme), "--check"]) == 0
    assert "| 1 | 2 |" in readme.read_text()
