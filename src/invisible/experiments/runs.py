"""Transitional alias of :mod:`invisible.runs` (run folders moved below every layer that writes them).

Remove once the last importer (the cloth and T-shirt run modules) uses :mod:`invisible.runs`.
"""

from ..runs import RunFolder, atomic_write_bytes, atomic_write_text  # noqa: F401
