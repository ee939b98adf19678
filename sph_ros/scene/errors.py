"""The exception of the scene room, and its warning."""


class SceneError(ValueError):
    """A scene that cannot be built; the message names the file, the key and what is allowed.

    Attributes: `source` (file path or label such as '<overrides>'), `key` (dotted key, or None),
    `reason` (what is wrong and what is allowed), `line` (1-based line in the file, or None)."""

    def __init__(self, source, key, reason, line=None):
        self.source = str(source)
        self.key = key
        self.reason = reason
        self.line = line
        text = f"{self.source}: {reason}" if key is None else f"{self.source}: key '{key}': {reason}"
        if line is not None:
            text += f" (line {line})"
        super().__init__(text)


class SceneWarning(UserWarning):
    """A scene that was built after a repair the user should know of (fluid regions that overlap,
    or that cross a wall or leave the container: their extra lattice points dropped, with counts).
    Attributes as SceneError's: `source`, `key` (the region, 'fluid[1]'), `reason`."""

    def __init__(self, source, key, reason):
        self.source = str(source)
        self.key = key
        self.reason = reason
        super().__init__(f"{self.source}: key '{key}': {reason}")
