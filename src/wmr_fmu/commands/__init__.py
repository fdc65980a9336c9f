"""Sub-commands of the ``wmr-fmu`` CLI (one module each)."""
