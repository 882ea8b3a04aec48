"""The run log: one MCAP file per run (docs/LOG.md), written, read, merged and repaired.

A shared leaf (imports neither side nor the top layer; the wire's dialect only, for the MAVLink
topics' schemas): `log` (the names callers import), `writer`, `reader`, `schemas` (the topics'
JSON schemas, /offboard/status's the one declaration of that record) and `scene` (the Foxglove
3D messages merge derives). Named for the run log the documents describe, not `log/`: the
repository's `logs/` folder holds the runs' files, this package the code that writes them.
"""
