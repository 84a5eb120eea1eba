"""The core every other part builds on: integer-nanosecond time (:mod:`.timebase`), the one
error hierarchy (:mod:`.errors`), ports, parameters and components (:mod:`.component`), messages
and their JSON Schemas (:mod:`.messages`), YAML files with the line of every key (:mod:`.yamlfile`),
the state protocol of components and its codec of plain values to JSON data (:mod:`.state`),
the caps on what an input file may ask for (:mod:`.limits`).

It imports nothing else of the twin.
"""
