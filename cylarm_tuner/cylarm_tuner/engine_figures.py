"""The report's native-vs-MuJoCo figures: one PNG per joint, and a still of the arm from MuJoCo.

    python -m cylarm_tuner.engine_figures [--out-dir out/report] [--duration 20]

The paper scenario of ot2fsmc (its shipped parameters) runs in process on both engines of the
simulator (plant_loop.py); `engines_joint{1,2,3}.png` show q_j(t) of both with the reference,
and their difference below. `mujoco_still.png` is the arm at the end of the episode from
MuJoCo's offscreen renderer (headless through EGL unless MUJOCO_GL says otherwise). Without
the mujoco package, or without a headless OpenGL, the figures it needs are skipped with a note
on stderr; the rest of the report does not depend on them.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault('MUJOCO_GL', 'egl')  # read when mujoco is first imported

VARIANT = 'ot2fsmc'
JOINT_LABELS = ('theta1 [rad]', 'l_c2 [m]', 'l_c3 [m]')


def _note(text: str) -> None:
    print(f'note: {text}', file=sys.stderr, flush=True)


def write(out_dir, duration: float = 20.0) -> list[str]:
    """Run the paper scenario on both engines, then write the figures into `out_dir`; the
    names of those written."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        _note('native vs MuJoCo figures skipped: the mujoco package is not installed '
              '(pip install mujoco)')
        return []
    from .plant_loop import run_loop, sim_values
    native = run_loop(sim_values('native'), VARIANT, duration)
    on_mujoco = run_loop(sim_values('mujoco'), VARIANT, duration)
    names = plot_engines(native, on_mujoco, Path(out_dir))
    still = _still(Path(out_dir) / 'mujoco_still.png', on_mujoco.q[-1])
    return names + ([still] if still else [])


def plot_engines(native, on_mujoco, out: Path) -> list[str]:
    """engines_joint{1,2,3}.png from the two runs given (plant_loop.run_loop's results)."""
    from .report_plots import new_figure, save_figure
    f_native, f_mujoco = float(native.metrics.cost), float(on_mujoco.metrics.cost)
    names = []
    for j in range(3):
        fig, ((top,), (bottom,)) = new_figure(2, 1, size=(7.0, 5.0), sharex=True,
                                              height_ratios=(2, 1))
        top.plot(native.t, native.q[:, j], label='native plant')
        top.plot(on_mujoco.t, on_mujoco.q[:, j], '--', label='MuJoCo')
        top.plot(native.t[:-1], native.r[:, j], ':', color='k', label='reference')
        top.set_ylabel(JOINT_LABELS[j])
        top.legend(loc='best', fontsize='small')
        top.set_title(f'{VARIANT}, paper scenario: joint {j + 1} on both engines (f native '
                      f'{f_native:.6f}, MuJoCo {f_mujoco:.6f})',
                      fontsize='medium')
        bottom.plot(native.t, on_mujoco.q[:, j] - native.q[:, j])
        bottom.set_ylabel('MuJoCo - native')
        bottom.set_xlabel('t [s]')
        names.append(save_figure(fig, out, f'engines_joint{j + 1}.png'))
    return names


def _still(path: Path, q) -> str | None:
    """The arm at joint positions q, rendered offscreen by MuJoCo into `path`; None if it
    cannot be. In a process of its own (given the MJCF and MuJoCo's qpos): a GL driver that
    aborts takes only that process."""
    from cylarm_sim_node import sim_settings

    from .plant_loop import sim_values
    p = sim_settings.settings(sim_values('mujoco')).plant
    qpos = p.initial(q, (0.0, 0.0, 0.0)).physics[1:1 + p.model.nq]  # after the time
    cmd = [sys.executable, '-m', 'cylarm_tuner.engine_figures', '--still', str(path),
           '--qpos', *(repr(float(x)) for x in qpos)]
    try:
        proc = subprocess.run(cmd, input=p.mjcf, capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        proc = None
    if proc is None or proc.returncode != 0 or not path.is_file():
        why = ('no answer within 120 s' if proc is None else
               ' '.join((proc.stderr.strip().splitlines() or [f'exit {proc.returncode}'])[-1:]))
        _note(f'MuJoCo still skipped: no offscreen OpenGL (MUJOCO_GL='
              f"{os.environ.get('MUJOCO_GL')}): {why}")
        return None
    return path.name


def render_still(path, mjcf: str, qpos) -> None:
    """Render the MJCF text at MuJoCo positions qpos into the PNG `path` (mujoco and matplotlib
    only: this runs in the still's own process)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import mujoco
    model = mujoco.MjModel.from_xml_string(mjcf)
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, 480, 640)
    try:
        renderer.update_scene(data, camera='overview')
        plt.imsave(path, renderer.render())
    finally:
        renderer.close()


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--out-dir', default='out/report')
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--still', metavar='PNG',
                    help='only render the MJCF on stdin at --qpos into PNG')
    ap.add_argument('--qpos', type=float, nargs='+')
    args = ap.parse_args(argv)
    if args.still:
        render_still(args.still, sys.stdin.read(), args.qpos)
        return 0
    Path(args.out_dir).mkdir(parents=True, exist_ok=True)
    names = write(args.out_dir, args.duration)
    print(f"wrote {args.out_dir}/: {', '.join(names) or 'nothing'}")
    return 0


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
