"""The one exception type for mistakes a user can make (bad audio, bad model file, bad settings).

Its message is a single sentence meant to be shown as-is in Blender's report or a CLI error.
"""


class UserError(Exception):
    """A problem the user can fix; str(error) is one sentence for the user."""
