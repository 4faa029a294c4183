"""Read the drag-force setup of a DEM input script (SPEC §7).

:func:`from_script` reads the ``region`` and ``fix ID group-ID
dragforce/field[/transient] ...`` lines of a DEM input script and returns the
configured :class:`~flowseq.force.DragForce` objects by fix ID.  It works in
two steps that can also be called on their own:

- :func:`parse_script` -- text to :class:`FixConfig` records (every
  keyword's value, the regions, absolute paths); reads and writes no file;
- :func:`build` -- one ``FixConfig`` to a ``DragForce``: builds the grid from
  the region and bin size, writes ``file_coords``, reads the field (or opens
  the sequence), and makes the drag law and the MRF.

=============  ==================================================================
module         holds
=============  ==================================================================
``lines``      logical lines: ``&`` continuation, ``#`` comments, tokens, :class:`Source`
``values``     DEM numbers, yes/no, file names, "did you mean" suggestions
``keywords``   the one table of the fix's keywords (:data:`KEYWORDS`)
``config``     the records :class:`RegionConfig`, :class:`FixConfig`, :class:`ScriptConfig`
``regions``    ``region`` lines, and looking regions up from a fix
``fix``        one fix line, read by walking the keyword table
``parse``      a whole script: :func:`parse_script`
``builder``    :func:`build`, :func:`from_script`
=============  ==================================================================
"""

from __future__ import annotations

from .builder import build, from_script
from .config import FixConfig, RegionConfig, ScriptConfig
from .keywords import EXTENSION_KEYWORDS, KEYWORDS, PAGE_KEYWORDS, STEADY, TRANSIENT, Keyword
from .lines import Source
from .parse import parse_script, parse_script_text

__all__ = [
    "from_script",
    "parse_script",
    "parse_script_text",
    "build",
    "FixConfig",
    "RegionConfig",
    "ScriptConfig",
    "Source",
    "Keyword",
    "KEYWORDS",
    "PAGE_KEYWORDS",
    "EXTENSION_KEYWORDS",
    "STEADY",
    "TRANSIENT",
]
