"""Benchmark of population sweeps (issue "Population studies").

Prints one line per figure, ``name: value unit``:

* ``sweep.inprocess_speed``: sim seconds per wall second of one in-process quick protocol
  (SCI2, the analysis topics recorded, as a sweep cell runs it); ``sweep.inprocess_loop_speed``
  the same loop recording nothing (what the nodes' logic costs on its own).
* ``sweep.cells_per_hour_1`` / ``sweep.cells_per_hour_2``: short cells (the bench's spec below)
  on a process pool of 1 and 2 workers, and ``sweep.scaling_ratio`` (2-worker rate over
  1-worker rate).
* ``sweep.ray_overhead_pct``: the same 2-worker sweep on local Ray against the process pool
  (Ray's start-up included: what a user waits for; with the bench's few cells that start-up
  is most of it).

``--quick`` runs fewer cells.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
import time
from pathlib import Path

SPEC = """
seed: 5
population:
  table_ii: [SCI2, UNI1]
  draw: {draw}
  templates: [SCI2, UNI2]
  distributions:
    impairment: {{uniform: [0.0, 0.6]}}
    phase_coupling_hz: {{uniform: [0.1, 0.4]}}
protocol:
  quick: true
  durations: {{A: 0.5, B: 8.0, C: 3.0, D: 4.0, E: 7.0, F: 2.0}}
  settle_s: 0.5
  order_seed: 3
"""


def _line(name: str, value: float, unit: str) -> None:
    print(f'{name}: {value:.3g} {unit}', flush=True)


def bench_speed() -> None:
    from pam_pogo_control.inprocess import (InProcessRecorder, InProcessWorkcell,
                                            graph_parameters, run_protocol_inprocess)
    from pam_pogo_control.protocol import QUICK_DURATIONS, ProtocolOptions
    with tempfile.TemporaryDirectory() as tmp:
        opts = ProtocolOptions(subject='SCI2', durations=dict(QUICK_DURATIONS), settle_s=1.0,
                               order_seed=3, out=Path(tmp) / 's', engine='inprocess')
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):      # the protocol's own lines
            run_protocol_inprocess(opts, progress=False,
                                   topics=InProcessRecorder.ANALYSIS_TOPICS)
        wall = time.perf_counter() - t0
        meta = (Path(tmp) / 's' / 'protocol.json').read_text()
        import json
        sim = json.loads(meta)['conditions'][-1]['end_s']
        _line('sweep.inprocess_speed', sim / wall, 'x_realtime')
        cell = InProcessWorkcell(graph_parameters(opts), None)
        cell.advance_to(10)
        cell.reset()
        t0 = time.perf_counter()
        cell.advance_to(10 + 5000)
        _line('sweep.inprocess_loop_speed', 10.0 / (time.perf_counter() - t0), 'x_realtime')


def _sweep(tmp: Path, name: str, draw: int, **kw) -> float:
    from pam_pogo_control.sweep import load_spec, run_sweep
    path = tmp / f'{name}.yaml'
    path.write_text(SPEC.format(draw=draw))
    spec = load_spec(path, tmp / name)
    t0 = time.perf_counter()
    summary = run_sweep(spec, stream=io.StringIO(), **kw)
    wall = time.perf_counter() - t0
    if summary['failed']:
        raise RuntimeError(f'bench sweep {name}: failed cells {summary["failed"]}')
    return summary['cells'] / wall * 3600.0


def bench_pool_and_ray(draw: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        one = _sweep(t, 'one', draw, workers=1)
        two = _sweep(t, 'two', draw, workers=2)
        ray = _sweep(t, 'ray', draw, use_ray=True)
    _line('sweep.cells_per_hour_1', one, 'cells/h')
    _line('sweep.cells_per_hour_2', two, 'cells/h')
    _line('sweep.scaling_ratio', two / one, '1')
    _line('sweep.ray_overhead_pct', 100.0 * (two / ray - 1.0), '%')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--quick', action='store_true')
    args = ap.parse_args()
    bench_speed()
    bench_pool_and_ray(2 if args.quick else 6)


if __name__ == '__main__':
    main()
