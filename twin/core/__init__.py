"""The core every other part builds on: integer-nanosecond time (:mod:`.timebase`), the one
error hierarchy (:mod:`.errors`), ports, parameters and components (:mod:`.component`), messages
and their JSON Schemas (:mod:`.messages`), YAML files with the line of every key (:mod:`.yamlfile`),
the caps on what an input file may ask for (:mod:`.limits`).

It imports nothing else of the twin.
"""
