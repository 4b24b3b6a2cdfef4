"""The FMI side: building the FMUs (pythonfmu, the C shim, the SSP file), loading and
checking them with fmpy (safe extraction, instances, compliance checks).

Needs fmpy, gcc and lxml; nothing here is bundled into an FMU.
"""
