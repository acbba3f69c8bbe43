"""Training configurations: each module's ``get_config()`` returns a ``SegNetConfig``."""
