"""The docs site's hook (mkdocs.yml): each part's steps in the student's guide come from the labs as data.

``<!-- guide: iii -->`` in a page becomes part (iii)'s text and its steps as a numbered list, from
``gantry_core.labs``: the same text the page shows under the part's heading and as its guide ("what to do next"),
so the two cannot say different things.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this tree's gantry_core, not an installed one

from gantry_core.labs import LABS

MARK = re.compile(r"<!-- guide: (\w+) -->")


def guide(key: str) -> str:
    """A part's text, then its steps as a numbered list (their **bold** names the page's controls), as Markdown."""
    found = [part for lab in LABS.values() for part in lab.parts if part.key == key]
    if not found:
        raise PluginError(f"<!-- guide: {key} --> names no part of gantry_core.labs")
    steps = "\n".join(f"{i}. {s}" for i, s in enumerate(found[0].steps, 1))
    return f"{found[0].text}\n\n**What to do next:**\n\n{steps}"


def on_page_markdown(markdown: str, **_: Any) -> str:
    return MARK.sub(lambda m: guide(m.group(1)), markdown)
