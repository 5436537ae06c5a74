"""The one exception family the CLI turns into a single clear line and a non-zero exit."""


class UserError(Exception):
    """An expected failure caused by input the user can fix (paths, shapes, names, options)."""
