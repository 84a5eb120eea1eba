"""The realistic truth world: one setting of every error source, with where each comes from.

:mod:`components.truth.setting` holds the values (set once for every experiment); the realistic
scenarios (``scenarios/realistic-*.yaml``) use them, and a test checks that they do.
"""
