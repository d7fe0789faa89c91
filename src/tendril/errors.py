"""The one error type for bad input from users: the CLI prints it, never a traceback."""


class InputError(ValueError):
    """Bad input (a file, a flag, a payload) described in words a user can act on."""
