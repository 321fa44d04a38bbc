"""The one error type of the bag layer."""


class BagError(Exception):
    """A bag cannot be written, read or recovered.  The message is one line, for the user."""
