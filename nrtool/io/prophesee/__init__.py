"""Prophesee / Metavision files: RAW (EVT 2.0 and EVT 3.0) and DAT, streamed with bounded memory.

- :mod:`~nrtool.io.prophesee.header`: the ASCII ``%`` header (dependency-free, used by
  detection);
- :mod:`~nrtool.io.prophesee.recording`: header reading, geometry and block reads shared by
- :mod:`~nrtool.io.prophesee.raw` (:class:`PropheseeRawRecording`, the EVT words decoded by
  :mod:`nrtool.io.evt`, a whole-stream read by :mod:`~nrtool.io.prophesee.onepass`) and
- :mod:`~nrtool.io.prophesee.dat` (:class:`PropheseeDatRecording`).

The package itself imports nothing, so :mod:`nrtool.io.sniff` can load the header parser
without numpy.
"""
