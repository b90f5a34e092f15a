"""Compiled C below every layer that uses it: building and caching libraries, and the small
helpers that are not the engine.

`build` compiles C with the system compiler or the `ziglang` package and caches each
library privately by the hash of its source (docs/security.md); circsim.fast builds the
kernel with it, circsim.results the CSV number formatter (numfmt.c) and circsim.rig the
slew limiter (native.c), both through `helpers`. It sits below fast, results and rig so
that none of them imports another for its C. No simulation here.
"""

# Told, with a sentence, before a library is compiled (the CLI writes it to stderr unless
# -q): a first run of a new circuit takes a noticeable moment, which should not pass in
# silence. The API leaves it None.
announce = None
