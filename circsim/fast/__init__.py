"""circsim's engine: every analysis's device evaluations and the transient's step loop in C.

Two libraries make a run: the core (engine.c with sparse.c: the step loop, Newton, LU,
truncation error, events, the bias point), the same for every circuit and compiled once
per machine and compiler, and the circuit's device library, which `codegen` writes per
netlist structure (devlib.c's helpers plus the generated device functions) and which the
core calls through function pointers. circsim.native.build compiles and caches both,
`kernel` binds a system to them (`Kernel`: bias point, states, linearisation), `transient`
drives the step loop, `stepping` and `holds` hold the step-control and bias-point facts. There is no
second engine: the independent reference integrator the kernel is tested against lives in
tests/reference.
"""
