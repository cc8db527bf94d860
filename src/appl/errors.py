"""The one base class of every user error in appl.

Each layer raises its own subclass (WorldError, ParamError, DatasetError, PolicyError, EvalError, ...), whose
message names the problem and the fix. Entry points (the command line, the browser interface, the ROS node)
catch `ApplError` and show that one line instead of a traceback.
"""

from __future__ import annotations


class ApplError(ValueError):
    """Bad input, a bad file or a bad setting. The message is one line that names the problem and the fix."""
