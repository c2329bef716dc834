"""Sub-commands of the ``ikt`` command line, one module each."""
