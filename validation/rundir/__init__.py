"""The sweep directory: what a sweep writes and the judge and the report read (below both).

:mod:`.store` (the directory's layout, its result files and their trust, the tables built from them),
:mod:`.results` (loading the tables and settings, and the selectors over runs), :mod:`.calibration`
(the calibration file and the unit of normalised wall time).
"""
