"""Studies on runs: the scenarios and regulators, comparisons, figures and the speed
benchmark. Importing this package loads neither fmpy nor matplotlib (``--help`` reads the
scenarios); the modules that need them import them.
"""
