"""Suite-wide test settings.

Each test session compiles into a kernel cache of its own (unless CIRCSIM_CACHE_DIR is set
already): what a test computes must not depend on the libraries and sparse plans earlier
runs left in ~/.cache/circsim. A plan cache there once hid a bug that an empty one showed.

Under CI (the `CI` environment variable, set by the CI runner) hypothesis runs
derandomized: the same examples on every run, so a submission's verdict does not depend on
which random cases one run happened to draw. Locally it explores new examples as usual and
remembers failures in .hypothesis/.
"""

import atexit
import os
import shutil
import tempfile

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

if not os.environ.get("CIRCSIM_CACHE_DIR"):
    _cache = tempfile.mkdtemp(prefix="circsim-test-kernels-")
    os.environ["CIRCSIM_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, True)
