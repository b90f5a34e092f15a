"""Inverse studies on a netlist: fitting parameters to data, and which parameters matter.

Both sit on top of the whole pipeline, like `circsim.sweep`: a study is many runs of one
netlist at other `.PARAM` values, each reduced to a vector of outputs (hemodynamic metrics,
`.MEAS` results, a model waveform sampled on a measured beat: `model`), run through the
sweep's executors (this process, local workers, Dask). `fit` is least squares on those
outputs against targets (`circsim.fit`), `sensitivity` their local and Sobol sensitivities
(`circsim.sensitivity`), `align` the beat alignment of a measured waveform. Nothing here
parses command lines or prints (circsim.commands.fit and .sensitivity do).
"""
