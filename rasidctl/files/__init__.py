"""Files the user hands us and files we write, both under the project's rules.

:mod:`.reading`: every user file read with bounds (a regular file, a size
limit, one-line refusals); :mod:`.writing`: every output created exclusively,
never through a symlink, never over an existing file.
"""
