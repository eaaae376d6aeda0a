"""The one exception type for mistakes a user can fix: the CLI prints its message as one line
and exits with status 2, without a traceback. Library code raises it (or a subclass) with a
message that names the thing that is wrong and how to fix it."""


class UserError(Exception):
    """Bad input: a missing dataroot, an unknown corruption, a checkpoint of another preset..."""
