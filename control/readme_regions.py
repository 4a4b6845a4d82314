"""Generated regions of a Markdown file: the text between ``<!-- generated: NAME -->`` and the next
``<!-- end generated -->`` line is owned by a generator and rewritten whole.

    find_regions(text) -> dict[str, str]                 # name -> current body
    replace_regions(text, bodies: dict[str, str]) -> str  # every region present, every body used
"""

from __future__ import annotations

import re

BEGIN = "<!-- generated: {name} -->"
END = "<!-- end generated -->"
_REGION = re.compile(r"^<!-- generated: ([\w.-]+) -->\n(.*?)^<!-- end generated -->$", re.M | re.S)


def find_regions(text: str) -> dict[str, str]:
    """Name -> body (the lines between the markers, with their final newline) of every region.

    Raises ValueError for a region name used twice or a begin marker without its end.
    """
    out: dict[str, str] = {}
    for m in _REGION.finditer(text):
        if m.group(1) in out:
            raise ValueError(f"generated region {m.group(1)!r} appears twice")
        out[m.group(1)] = m.group(2)
    begins = re.findall(r"^<!-- generated: ([\w.-]+) -->$", text, re.M)
    unclosed = [b for b in begins if b not in out]
    if unclosed or len(begins) != len(out):
        raise ValueError(f"generated region(s) {unclosed or begins} lack the '{END}' line")
    return out


def replace_regions(text: str, bodies: dict[str, str]) -> str:
    """Rewrite each region's body; the regions of ``text`` and the keys of ``bodies`` must match."""
    present = find_regions(text)
    missing, unknown = sorted(set(bodies) - set(present)), sorted(set(present) - set(bodies))
    if missing or unknown:
        raise ValueError(
            f"generated regions: missing in the file {missing}, unknown to the generator {unknown}"
        )

    def body(m: re.Match) -> str:
        new = bodies[m.group(1)]
        return BEGIN.format(name=m.group(1)) + "\n" + new + ("" if new.endswith("\n") else "\n") + END

    return _REGION.sub(body, text)
