"""Loading and checking FMUs with fmpy: safe extraction, instances, compliance checks.

Nothing here is bundled into an FMU.
"""
