"""Campaigns: many seeded runs of one scenario over grids and random draws of its parameters. The
campaign file and its runs (:mod:`.campaign`), running it with resume (:mod:`.sweep`,
:mod:`.progress`), on local worker processes (:mod:`.local_executor`) or a Dask cluster
(:mod:`.dask_executor`), one run in a worker (:mod:`.worker`), the results table (:mod:`.table`),
grids over swapped classes (:mod:`.swaps`), campaigns forked from a shared prefix
(:mod:`.forked`), the lock that keeps one campaign per output folder (:mod:`.outlock`).
"""
