"""Suite-wide test settings.

Under CI (the `CI` environment variable, set by the CI runner) hypothesis runs
derandomized: the same examples on every run, so a submission's verdict does not depend on
which random cases one run happened to draw. Locally it explores new examples as usual and
remembers failures in .hypothesis/.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
