"""``kite-train``: train KITE's decoders (from kinematics alone) and intent policies (from source demos).

    kite-train decoders                                  # E, R and every built-in's decoder, jointly
    kite-train decoders --embodiments WujiHand Gripper   # a subset, jointly (E retrained)
    kite-train decoders --embodiment-file my_hand.urdf   # one new robot against the frozen E
    kite-train decoders --no-latent --embodiments WujiHand   # the ablation: decoders on the contacts, no z
    kite-train policy --task CubePick --source Gripper --demos 400
    kite-train policy --task BottlePump --source WujiHand --target AllegroHand --target-demos 10   # few-shot
    kite-train report                                    # held-out decoder report of the installed checkpoints

Checkpoints go to ``--out`` (default the user folder, ``$KITE_DATA_DIR/checkpoints``),
where ``kite-eval --agent kite`` finds them before the shipped ones. Each run prints its
wall time, writes a training-curve PNG (``--plot``, needs matplotlib) and a JSON report:
for decoders the held-out realisation report per robot
(:func:`kite_agents.train_decoders.report`), for a policy its held-out figures.
Policy demos are the Minari datasets of ``kite-demos`` (recorded on the spot if missing).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import kite_envs
from kite_agents import checkpoints
from kite_agents.labels import LET_UP
from kite_envs.embodiments.arguments import add_robot_file_arguments, given, robot_file_options

KITE_VERSION = "1"  # the architecture and training recipe; stored in every checkpoint
MAX_SOURCE_DEMOS = 800  # the paper's budget per task
FINETUNE_STEPS = 500  # few-shot: gradient steps on the target's demonstrations
FINETUNE_LR = 3e-4
TARGET_SHARE = 0.5  # few-shot: share of each fine-tuning batch drawn from the target's demonstrations


def _plot(history: list[dict[str, float]], keys: list[str], path: Path, title: str) -> str:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "(no plot: matplotlib is not installed; pip install matplotlib)"
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key in keys:
        ax.plot([h["step"] for h in history], [h[key] for h in history], label=key)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def _report_line(rep: dict[str, Any]) -> str:
    return (f"  {rep['embodiment']:<12} held-out contact error median / p90 (mm): identity "
            f"{rep['identity']['median_mm']:.0f}/{rep['identity']['p90_mm']:.0f}, decoder "
            f"{rep['decoder']['median_mm']:.0f}/{rep['decoder']['p90_mm']:.0f}, decoder+refine "
            f"{rep['decoder_refined']['median_mm']:.1f}/{rep['decoder_refined']['p90_mm']:.1f}, IK from q_t "
            f"{rep['ik_from_q_t']['median_mm']:.1f}/{rep['ik_from_q_t']['p90_mm']:.1f}; normals (deg) decoder "
            f"{rep['decoder']['median_deg']:.0f}, decoder+refine {rep['decoder_refined']['median_deg']:.0f}; "
            f"readout {rep['readout_median_mm']:.1f} mm")


def report_command(args: argparse.Namespace) -> int:
    import torch

    from kite_agents import train_decoders
    from kite_agents.models import load_decoder, load_encoder

    names = args.embodiments or list(kite_envs.embodiments.names())
    encoder, readout, _ = load_encoder()
    reports = []
    for name in names:
        emb = kite_envs.embodiments.load(name)
        deployed = load_decoder(emb)
        with torch.no_grad():
            rep = train_decoders.report(emb, encoder, readout, deployed.decoder, samples=args.report_samples,
                                        refined_samples=args.refined_samples)
        reports.append(rep)
        print(_report_line(rep), flush=True)
    if args.report:
        Path(args.report).write_text(json.dumps(reports, indent=1))
        print(f"report: {args.report}")
    return 0


def train_decoders_command(args: argparse.Namespace) -> int:
    import torch

    from kite_agents import no_latent, train_decoders
    from kite_agents.models import load_encoder

    out = Path(args.out) if args.out else checkpoints.user_dir()
    if args.no_latent and args.embodiment_file:
        raise SystemExit("kite-train: --no-latent takes built-ins (--embodiments), not --embodiment-file")
    if given(args) and not args.embodiment_file:
        raise SystemExit(f"kite-train: {', '.join(given(args))} are import options for --embodiment-file")
    if args.no_latent:
        names = args.embodiments or list(kite_envs.embodiments.names())
        embodiments = [kite_envs.embodiments.load(n) for n in names]
        frozen, frozen_digest = (no_latent.FlatContacts(), no_latent.FlatReadout()), "none (no latent)"
    elif args.embodiment_file:
        embodiment = kite_envs.embodiments.load(args.embodiment_file, name=args.name, **robot_file_options(args))
        embodiments = [embodiment]
        encoder, readout, frozen_digest = load_encoder()
        frozen: tuple | None = (encoder, readout)
    else:
        names = args.embodiments or list(kite_envs.embodiments.names())
        embodiments = [kite_envs.embodiments.load(n) for n in names]
        frozen, frozen_digest = None, ""
    start = time.perf_counter()
    intent_dim = no_latent.FLAT_DIM if args.no_latent else train_decoders.INTENT_DIM
    result = train_decoders.train(embodiments, steps=args.steps, batch=args.batch, seed=args.seed, encoder=frozen,
                                  intent_dim=intent_dim)
    print(f"trained {', '.join(e.name for e in embodiments)} in {result.seconds:.0f} s "
          f"({result.triples / result.seconds * 60 / 1e6:.2f} M triples/min incl. training)")
    meta = {"kite_version": KITE_VERSION, "suite_version": kite_envs.__version__, "steps": args.steps,
            "batch": args.batch, "seed": args.seed, "seconds": round(result.seconds, 1)}
    if frozen:
        encoder_digest = frozen_digest
    else:
        encoder_path = checkpoints.save(out, checkpoints.ENCODER_FILE,
                                        {"encoder": result.encoder, "readout": result.readout}, meta)
        encoder_digest = checkpoints.sha256(encoder_path)
    reports = []
    for emb in embodiments:
        file = no_latent.decoder_file(emb) if args.no_latent else checkpoints.decoder_file(emb)
        path = checkpoints.save(out, file, {"decoder": result.decoders[emb.name]},
                                {**meta, "embodiment": emb.name, "joint_names": list(emb.joint_names), "width": 256,
                                 "frozen_encoder": bool(frozen), "encoder_sha256": encoder_digest,
                                 "no_latent": bool(args.no_latent)})
        print(f"wrote {path}")
        if args.report_samples:
            with torch.no_grad():
                rep = train_decoders.report(emb, result.encoder, result.readout, result.decoders[emb.name],
                                            samples=args.report_samples, refined_samples=args.refined_samples)
            reports.append(rep)
            print(_report_line(rep))
    keys = ["decoder_mse"] + ([] if frozen else ["readout_loss"]) + [f"mse/{e.name}" for e in embodiments]
    stem = "decoders-nolatent" if args.no_latent else "decoders"
    print(_plot(result.history, keys, Path(args.plot or out / f"{stem}-curve.png"), "decoder training"))
    report_path = Path(args.report or out / f"{stem}-report.json")
    report_path.write_text(json.dumps({"meta": meta, "reports": reports, "history": result.history}, indent=1))
    print(f"report: {report_path}; total {time.perf_counter() - start:.0f} s")
    return 0


def train_policy_command(args: argparse.Namespace) -> int:
    from kite_agents import train_policy
    from kite_agents.models import load_encoder, load_policy
    from kite_envs import demos

    if not 0.0 <= args.occlusion <= 1.0:
        raise SystemExit(f"kite-train: --occlusion is a share of the clouds, 0..1, got {args.occlusion}")
    if not 1 <= args.demos <= MAX_SOURCE_DEMOS:
        raise SystemExit(f"kite-train: --demos must be 1..{MAX_SOURCE_DEMOS} (the paper's budget), got {args.demos}")
    task = {t.lower(): t for t in kite_envs.TASKS}.get(args.task.lower())
    if task is None:
        raise SystemExit(f"kite-train: unknown task {args.task!r}; valid: {', '.join(kite_envs.TASKS)}")
    source = kite_envs.embodiments.load(args.source).name
    encoder, _readout, encoder_digest = load_encoder()
    target, initial, n_target = None, None, int(args.target_demos or 0)
    if not 0 <= n_target <= MAX_SOURCE_DEMOS:
        raise SystemExit(f"kite-train: --target-demos must be 0..{MAX_SOURCE_DEMOS}, got {n_target}")
    if n_target:
        if not args.target:
            raise SystemExit("kite-train: --target-demos needs --target (the robot whose demonstrations fine-tune pi)")
        target = kite_envs.embodiments.load(args.target).name
        initial, _, _ = load_policy(task, source, encoder_digest)
    frames = train_policy.demo_frames(demos.load_or_record(task, source, args.demos), max_episodes=args.demos,
                                      let_up=args.let_up)
    emphasis = None
    if n_target:
        # Fine-tuned on the target's N demonstrations beside the source's, the target's drawn
        # as TARGET_SHARE of every batch: tuned on the N alone, pi forgot the source's
        # (KeyboardPress Wuji -> Allegro, 20 episodes: 20/20 zero-shot, 0/20 after 10 Allegro demos).
        extra = train_policy.demo_frames(demos.load_or_record(task, target, n_target), max_episodes=n_target,
                                         let_up=args.let_up)
        emphasis = np.concatenate([np.zeros(len(frames.labels), bool), np.ones(len(extra.labels), bool)])
        frames = train_policy.Frames.concat([frames, extra])
    steps = args.steps if args.steps is not None else (FINETUNE_STEPS if n_target else 3000)
    result = train_policy.train(frames, encoder, steps=steps, seed=args.seed, initial=initial,
                                lr=FINETUNE_LR if n_target else 1e-3, anchored=args.head == "anchored",
                                occlusion=args.occlusion, emphasis=emphasis,
                                emphasis_share=TARGET_SHARE if n_target else 0.0, flagged_first=args.flagged_first)
    what = (f"fine-tuned on {n_target} {target} demonstrations beside {args.demos} {source} ones" if n_target
            else "trained")
    print(f"{what}: pi for {task} from {source} ({result.episodes} episodes, {result.frames} frames) "
          f"in {result.seconds:.0f} s; held out: {json.dumps(result.validation)}")
    out = Path(args.out) if args.out else checkpoints.user_dir()
    meta = {"kite_version": KITE_VERSION, "suite_version": kite_envs.__version__, "task": task, "source": source,
            "episodes": result.episodes, "frames": result.frames, "steps": steps, "seed": args.seed,
            "seconds": round(result.seconds, 1), "num_features": int(frames.features.shape[-1]),
            "encoder_sha256": encoder_digest, "validation": result.validation,
            "target": target, "target_demos": n_target, "anchored": bool(result.policy.anchored),
            "target_share": TARGET_SHARE if n_target else 0.0,
            "occlusion": args.occlusion, "let_up": args.let_up,
            "flagged_first": bool(result.policy.flagged_first)}
    name = checkpoints.policy_file(task, source, target, n_target)
    path = checkpoints.save(out, name, {"policy": result.policy}, meta)
    print(f"wrote {path}")
    print(_plot(result.history, ["z_mse", "loss"], Path(args.plot or out / name.replace(".safetensors", "-curve.png")),
                f"pi {task} from {source}"))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kite-train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="{decoders,policy,report}")
    dec = sub.add_parser("decoders", help="train E, R and decoders on synthetic triples (kinematics only)")
    dec.add_argument("--embodiments", nargs="+", metavar="NAME", help="built-ins to train jointly (default: all)")
    dec.add_argument("--embodiment-file", metavar="PATH", help="a URDF/MJCF robot: train its decoder against the frozen E")
    dec.add_argument("--name", help="name for --embodiment-file (default: from the file)")
    add_robot_file_arguments(dec.add_argument_group("import options for --embodiment-file"))
    dec.add_argument("--no-latent", action="store_true",
                     help="the ablation: decoders conditioned on the canonical contacts, not on z (kite-nolatent)")
    dec.add_argument("--steps", type=int, default=4000)
    dec.add_argument("--batch", type=int, default=256, help="triples per embodiment per step")
    dec.add_argument("--report-samples", type=int, default=2000, help="held-out triples per robot (0: no report)")
    dec.add_argument("--refined-samples", type=int, default=100)
    rep = sub.add_parser("report", help="the held-out decoder report of the installed checkpoints")
    rep.add_argument("--embodiments", nargs="+", metavar="NAME", help="built-ins (default: all)")
    rep.add_argument("--report-samples", type=int, default=2000)
    rep.add_argument("--refined-samples", type=int, default=100)
    rep.add_argument("--report", help="JSON report path")
    pol = sub.add_parser("policy", help="train pi on source demonstrations (imitation in z-space)")
    pol.add_argument("--task", required=True)
    pol.add_argument("--source", required=True)
    pol.add_argument("--demos", type=int, default=400, help=f"source episodes (at most {MAX_SOURCE_DEMOS})")
    pol.add_argument("--steps", type=int, default=None, help=f"gradient steps (default 3000; {FINETUNE_STEPS} "
                     "when fine-tuning)")
    pol.add_argument("--head", choices=("anchored", "pooled"), default="anchored",
                     help="anchored: patch centroids point at cloud points (default); pooled: regressed "
                     "from the pooled cloud feature (the earlier head)")
    pol.add_argument("--let-up", choices=LET_UP, default="presses",
                     help="which demonstrated contacts moving out along their normals the labels follow out "
                     "instead of pushing in: presses only (default; a grasp is squeezed however its contacts "
                     "move) or all (the rule the shipped BottlePump pis were trained with)")
    pol.add_argument("--flagged-first", action="store_true",
                     help="every point of the flagged part (the next key, the pump head) in each cloud subsample pi "
                     "reads, in training and at run time, the rest at random (default: all at random)")
    pol.add_argument("--occlusion", type=float, default=0.5, metavar="P",
                     help="share of training clouds with a random 2-6 cm blob of points dropped, as a link "
                     "in the line of sight would (occlusion augmentation; 0: none; default 0.5)")
    pol.add_argument("--target", help="few-shot: the robot whose demonstrations fine-tune the source's pi")
    pol.add_argument("--target-demos", type=int, default=0, metavar="N",
                     help="few-shot: fine-tune the shipped/user pi of --source on N --target demonstrations "
                     "beside --demos source ones (the target's half of every batch)")
    for p in (dec, pol):
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--out", help="checkpoint folder (default: the user folder)")
        p.add_argument("--plot", help="training-curve PNG path")
        p.add_argument("--report", help="JSON report path") if p is dec else None
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "decoders":
            return train_decoders_command(args)
        if args.command == "report":
            return report_command(args)
        return train_policy_command(args)
    except (ValueError, LookupError, ImportError) as err:
        print(f"kite-train: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
