"""The compiled transient engine: the step loop of circsim.solve.transient in generated C.

`codegen` writes one C source per netlist structure (engine.c plus the device code),
`build` compiles and caches it, `kernel` runs it behind the `Transient` interface and
chooses between it and the Python engine (`make_transient`). The Python engine is the
reference: the kernel performs the same operations in the same order, and the engine tests
run on both.
"""
