"""The compiled transient engine: the step loop of circsim.solve.transient in C.

Two libraries make a run: the core (engine.c with sparse.c: the step loop, Newton, LU,
truncation error, events), the same for every circuit and compiled once per machine and
compiler, and the circuit's device library, which `codegen` writes per netlist structure
(devlib.c's helpers plus the generated device functions) and which the core calls through
function pointers. `build` compiles and caches both, `kernel` runs them behind the
`Transient` interface and chooses between them and the Python engine (`make_transient`).
The Python engine is the reference: the kernel performs the same operations in the same
order, and the engine tests run on both.
"""

# Told, with a sentence, before a library is compiled (the CLI writes it to stderr unless
# -q): a first run of a new circuit takes a noticeable moment, which should not pass in
# silence. The API leaves it None.
announce = None
