"""`daor export RUN`: the run's decision step as an ONNX model, for onnxruntime."""

from __future__ import annotations

import argparse


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("export", help="the run's decision step as ONNX (onnxruntime)")
    p.add_argument("run", help="a trained run directory")
    p.add_argument("--onnx", default=None, metavar="FILE",
                   help="where to write it (default RUN/model.onnx, where "
                        "ActiveRecognizer.load(RUN, backend='onnxruntime') reads it)")
    p.set_defaults(func=run_export)


def run_export(args: argparse.Namespace) -> int:
    from pathlib import Path

    import torch

    from daor.atomic import atomic_path
    from daor.errors import InputError
    from daor.folder_lock import folder_lock
    from daor.model.decision import export_onnx, first_view_weights, session_feeds
    from daor.output_paths import check_output_file
    from daor.recognizer import onnx_session
    from daor.train.checkpoint import load_network
    from daor.train.run_dir import ONNX_NAME, require_run_dir

    try:
        import onnx  # noqa: F401  (torch's exporter needs both)
        import onnxscript  # noqa: F401
    except ModuleNotFoundError as err:
        raise InputError(f"`daor export` needs {err.name}: pip install \"daor[onnx]\"") from None
    run = require_run_dir(args.run)
    net = load_network(run)
    target = check_output_file(args.onnx or run / ONNX_NAME, "onnx")
    with folder_lock(run), atomic_path(target) as tmp:
        export_onnx(net, str(tmp))
        session = onnx_session(tmp)
        size, c = net.constructor_args.get("image_size"), net.num_classes
        obs = (torch.randint(0, 256, (1, size, size, 3), dtype=torch.uint8,
                             generator=torch.Generator().manual_seed(0))
               if size is not None else torch.full((1, c), 1.0 / c))
        with torch.no_grad():
            ref = net.step(obs, net.initial_state(1), None)
        _, log_post, q = session.run(None, session_feeds(
            session, obs.numpy(), net.initial_state(1).numpy(),
            first_view_weights(net.num_actions).numpy()))
        gap = float((torch.from_numpy(log_post).exp() - ref.label_log_posterior.exp()).abs().max())
        same = int(q.argmax()) == int(ref.q.argmax())
    print(f"wrote {Path(target)}: one decision checked against torch (belief within "
          f"{gap:.1e}, {'the same' if same else 'ANOTHER'} action)")
    return 0 if same else 1
