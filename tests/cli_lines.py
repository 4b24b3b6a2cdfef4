"""What the CLI may write on stderr besides its one error line."""

import re

#: A progress line (``[i/N] name: ...``, cosim/progress.py) or a build line.
PROGRESS = re.compile(r"\[\d+/\d+\] |building ")
