"""Part 2: the bare onnxruntime call on ``model.onnx`` (``run`` and ``run_with_iobinding``)."""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from hil.latency.stats import perf_ns, summarize_ns

# --- part 2: the bare onnxruntime call -----------------------------------------------------------------


class OrtCall:
    """One session (1 thread, sequential), one pre-allocated input, two ways to call it."""

    METHODS: Final = ("run", "iobinding")

    def __init__(self, path: Path, sample: Sequence[float]) -> None:
        import onnxruntime as ort

        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        graph_input = self.session.get_inputs()[0]
        graph_output = self.session.get_outputs()[0]
        dtype = np.float64 if graph_input.type == "tensor(double)" else np.float32
        self.x = np.zeros((1, int(graph_input.shape[-1])), dtype=dtype)
        self.x[0, : len(sample)] = sample
        self.feed = {graph_input.name: self.x}
        self.binding = self.session.io_binding()
        self.binding.bind_cpu_input(graph_input.name, self.x)
        out_shape = [1 if not isinstance(d, int) else d for d in graph_output.shape]
        out_dtype = np.float64 if graph_output.type == "tensor(double)" else np.float32
        self.y = np.zeros(out_shape, dtype=out_dtype)
        self.y_value = ort.OrtValue.ortvalue_from_numpy(self.y)
        self.binding.bind_ortvalue_output(graph_output.name, self.y_value)
        self.samples: dict[str, array[int]] = {method: array("q") for method in self.METHODS}
        self.version = ort.__version__
        self.check()

    def check(self) -> None:
        """Both methods give the same logits (so both are honest calls of the same model)."""
        (logits,) = self.session.run(None, self.feed)
        self.session.run_with_iobinding(self.binding)
        if not np.array_equal(np.asarray(logits), self.y):
            raise RuntimeError("onnxruntime: run and run_with_iobinding disagree")

    def run(self, method: str, n: int, record: bool) -> None:
        perf = perf_ns
        chunk = array("q", bytes(8 * n))
        if method == "run":
            call, feed = self.session.run, self.feed
            for i in range(n):
                t0 = perf()
                call(None, feed)
                chunk[i] = perf() - t0
        else:
            call_b, binding = self.session.run_with_iobinding, self.binding
            for i in range(n):
                t0 = perf()
                call_b(binding)
                chunk[i] = perf() - t0
        if record:
            self.samples[method].extend(chunk)

    def report(self) -> dict[str, Any]:
        methods = {method: summarize_ns(samples) for method, samples in self.samples.items()}
        chosen = min(methods, key=lambda m: (methods[m]["p50_us"], methods[m]["p99_us"]))
        return {
            "methods": methods,
            "chosen": chosen,
            "call": {
                "run": "session.run(None, {input: x}), x pre-allocated [1, n]",
                "iobinding": "session.run_with_iobinding(binding), input and output OrtValue bound once",
            },
            "session": "intra_op_num_threads=1, inter_op_num_threads=1, ORT_SEQUENTIAL, CPUExecutionProvider",
            "onnxruntime_version": self.version,
            **{key: methods[chosen][key] for key in ("p50_us", "p99_us", "max_us", "mean_us", "n")},
        }
