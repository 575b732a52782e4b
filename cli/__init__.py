"""The `eventkg` command: one module per top-level command, each with `register(subparsers)`.

The CLI sits above every other package (it wires services, evaluation and benchmarks together);
nothing imports it. Heavy imports stay inside the handlers so `eventkg --help` is fast.
"""
