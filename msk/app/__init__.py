"""The only layer that wires a backend, a controller and the logs together: ``msk run``, ``msk collect``."""
