"""`tadpo export CKPT OUT`: a self-contained deployable model of a checkpoint's policy (TorchScript, or ONNX with
``--onnx``), or (``--policy-only``) the checkpoint without the learner's optimizer and RNG state: what a teacher actor
needs, a third of the size."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export", help="write a self-contained TorchScript (or ONNX) model of a checkpoint's mode action",
        description=(
            "Trace the policy of CKPT (a learner checkpoint) to a frozen TorchScript file OUT that maps a batch of "
            "observations {field: [B, ...]} to the clipped mean action [B, A]. OUT needs torch only: "
            "`torch.jit.load(OUT)(obs)`; `tadpo eval --controller policy --checkpoint OUT` also accepts it. "
            "With --onnx, OUT is an ONNX model instead (any ONNX runtime). "
            "The export is checked against the eager policy on random observations before it is reported written."),
    )
    p.add_argument("checkpoint", metavar="CKPT", help="learner checkpoint (.pt, e.g. runs/RUN/latest.pt)")
    p.add_argument("out", metavar="OUT", help="output file (e.g. policy.ts)")
    p.add_argument("--check-samples", type=int, default=16, metavar="N",
                   help="random observations the export is compared on (default 16)")
    p.add_argument("--atol", type=float, default=1e-5, help="largest allowed |export - eager| (default 1e-5)")
    p.add_argument("--onnx", action="store_true",
                   help="write ONNX instead (OUT e.g. policy.onnx): one input per observation field, named by it, "
                        "output 'action'; checked with onnxruntime like the TorchScript file (the onnx extra)")
    p.add_argument("--policy-only", action="store_true",
                   help="write a tadpo checkpoint of the policy alone (weights, spec, net, algo, version, env; no "
                        "optimizer or RNG state) instead of TorchScript: usable as --teacher CKPT and by tadpo eval, "
                        "not by --resume")
    p.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    import sys

    from policy.checkpoint import load_policy
    from policy.eval_controller import trained_view
    from policy.export import check_export, export_policy, load_exported

    try:
        model, ckpt = load_policy(args.checkpoint)
    except (FileNotFoundError, ValueError) as err:
        print(f"tadpo export: {err}", file=sys.stderr)
        return 1
    if args.policy_only:
        return _write_policy_only(model, ckpt, args.out)
    meta = {"algo": ckpt.get("algo", "?"), "version": int(ckpt["version"]), "view": trained_view(ckpt)}
    if args.onnx:
        try:
            from policy.export_onnx import OnnxPolicy, export_onnx
        except ImportError as err:
            print(f"tadpo export: --onnx needs the onnx extra (pip install -e '.[onnx]'): {err}", file=sys.stderr)
            return 1
        path = export_onnx(model, args.out, meta)
        module = OnnxPolicy(path)
    else:
        path = export_policy(model, args.out, meta)
        module, _ = load_exported(path)
    err = check_export(model, module, n=args.check_samples)
    if err > args.atol:
        print(f"tadpo export: {path} differs from the eager policy by {err:.3g} > {args.atol:g}", file=sys.stderr)
        return 1
    print(f"exported {ckpt.get('algo', '?')} v{ckpt['version']} -> {path} (max |export - eager| = {err:.2g})")
    return 0


def _write_policy_only(model, ckpt: dict, out: str) -> int:
    from pathlib import Path

    import torch

    from policy.checkpoint import load_policy, policy_payload, trained_env, trained_world

    env = trained_env(ckpt)
    payload = policy_payload(model, str(ckpt.get("algo", "?")), int(ckpt["version"]), env=env,
                             world=trained_world(ckpt))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, out)
    check, _ = load_policy(out)
    same = all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), check.state_dict().values()))
    if not same:
        print(f"tadpo export: {out} does not read back as the same policy", flush=True)
        return 1
    print(f"wrote policy-only checkpoint {out} ({payload['algo']} v{payload['version']}, env {env or '?'}, "
          f"{Path(out).stat().st_size / 1e6:.1f} MB)")
    return 0
