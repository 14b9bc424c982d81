"""`daor export RUN`: the run's decision step as an ONNX model, for onnxruntime."""

from __future__ import annotations

import argparse

from daor.cli.deprecated import DeprecatedFlag


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("export", help="the run's decision step as ONNX (onnxruntime)")
    p.add_argument("run", help="a trained run directory")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="where to write it (default RUN/model.onnx, where "
                        "ActiveRecognizer.load(RUN, backend='onnxruntime') reads it)")
    p.add_argument("--onnx", action=DeprecatedFlag, new="--out", dest="out",
                   help=argparse.SUPPRESS)
    p.set_defaults(func=run_export)


def run_export(args: argparse.Namespace) -> int:
    from pathlib import Path

    from daor.common.atomic import atomic_path
    from daor.common.errors import InputError
    from daor.common.folder_lock import folder_lock
    from daor.common.output_paths import check_output_file
    from daor.model.decision import PROBE_TOLERANCE, export_onnx, probe_gap
    from daor.recognizer import onnx_session
    from daor.run.directory import ONNX_NAME, read_summary, require_run_dir
    from daor.run.weights import load_network

    try:
        import onnx  # noqa: F401  (torch's exporter needs both)
        import onnxscript  # noqa: F401
    except ModuleNotFoundError as err:
        raise InputError(f"`daor export` needs {err.name}: pip install \"daor[onnx]\"") from None
    run = require_run_dir(args.run)
    read_summary(run)  # a finished run only: its weights are the final ones
    net = load_network(run)
    target = check_output_file(args.out or run / ONNX_NAME, "out")
    with folder_lock(run), atomic_path(target) as tmp:
        export_onnx(net, str(tmp))
        gap, same = probe_gap(net, onnx_session(tmp))
    print(f"wrote {Path(target)}: one decision checked against torch (belief within "
          f"{gap:.1e}, {'the same' if same else 'ANOTHER'} action)")
    return 0 if same and gap <= PROBE_TOLERANCE else 1
