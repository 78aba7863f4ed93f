"""Install a campaign's best tuned set of each variant as the controller's shipped parameter file.

    python -m cylarm_tuner.install_best --campaign out/campaign
        [--config-dir cylarm_controller_node/cylarm_controller_node/config] [--dry-run]

For each (campaign variant -> file): smc -> smc.yaml, t1fsmc -> t1fsmc.yaml, t2fsmc ->
ot2fsmc.yaml (the optimised type-2 law; t2fsmc.yaml keeps the untuned defaults, the "before
tuning" set). The best set is the seed with the lowest tuning cost (the campaign summary's
rule). The file is the tune's own parameter file (its header: cost, options, the ``tune``
command that reproduces it) with ``variant`` set to the file's variant, and two header lines
naming the campaign command and the chosen seed; its "load with" line names the installed file
(for the default --config-dir, where ``ros2 pkg prefix`` finds it installed). A variant
without a finished tune is skipped (one line says so); a campaign file or record that is not
whole is refused (exit 2, one line naming it), before any file is written.
"""
from __future__ import annotations

import sys
from pathlib import Path

import yaml

from cylarm_common.exits import EXIT_OK
from cylarm_controller_node import schema

from . import campaign_files
from .cli import OneLineParser
from .files import atomic_write

#: campaign variant -> the variant (and file) it becomes
TARGETS = {'smc': 'smc', 't1fsmc': 't1fsmc', 't2fsmc': 'ot2fsmc'}
DEFAULT_CONFIG_DIR = Path('cylarm_controller_node/cylarm_controller_node/config')
#: The default --config-dir's files where the package installs them.
INSTALLED_CONFIG = '$(ros2 pkg prefix cylarm_controller_node)/share/cylarm_controller_node/config'


def best_seed(out, variant: str, recs: dict | None = None) -> int | None:
    spec = campaign_files.load_spec(out)
    recs = campaign_files.records(out, spec) if recs is None else recs
    return campaign_files.summary(spec, recs)['variants'].get(variant, {}).get('best_seed')


class NoTune(LookupError):
    """The campaign has no finished tune of the variant (yet)."""


def installed_text(out, variant: str, target: str, recs: dict | None = None,
                   load_path: str | None = None) -> tuple[str, int]:
    """(file text, seed) of the best set of ``variant`` in the campaign ``out``, for ``target``;
    ``recs``: the campaign's records, if read already; ``load_path``: where the file is loaded
    from (its "load with" line; default: INSTALLED_CONFIG)."""
    doc = campaign_files.load_campaign(out)
    spec = campaign_files.CampaignSpec.from_dict(doc['spec'])
    seed = best_seed(out, variant, recs)
    if seed is None:
        raise NoTune(f'{out}: no finished {variant} tune')
    path = spec.tune_options(str(out), variant, seed).out
    text = Path(path).read_text()
    load_path = load_path or f'{INSTALLED_CONFIG}/{target}.yaml'
    header = [ln[2:] if ln.startswith('# ') else ln[1:] for ln in text.splitlines()
              if ln.startswith('#')]
    # the tune's "load with" names the tune's own file, in the campaign folder
    header = [f'load with: --ros-args --params-file {load_path}'
              if ln.startswith('load with: ') else ln for ln in header]
    try:
        values = schema.load_params_file(path)
    except (yaml.YAMLError, AttributeError, TypeError) as exc:  # not YAML, not a params tree
        raise ValueError(f'{path}: not a ROS parameter file ({" ".join(str(exc).split())})') \
            from None
    values['variant'] = target
    reasons = schema.validate(values)
    if reasons:
        raise ValueError(f'{path}: ' + '; '.join(reasons))
    header += [f"campaign: {doc['command']}",
               f'installed as {target}: the best of {len(spec.seeds)} seeds by tuning cost, '
               f'seed {seed} (the tune {Path(path).relative_to(out)} of the campaign folder)']
    return schema.dump_params(values, schema.NODE_NAME, header='\n'.join(header)), seed


def main(argv=None) -> int:
    ap = OneLineParser(prog='python -m cylarm_tuner.install_best', see_help=True,
                       description=__doc__.splitlines()[0],
                       epilog='Exit status: 0 done (variants without a finished tune skipped), '
                       '2 an unusable campaign folder or parameter file.')
    ap.add_argument('--campaign', required=True, help='campaign folder')
    ap.add_argument('--config-dir', default=str(DEFAULT_CONFIG_DIR))
    ap.add_argument('--dry-run', action='store_true', help='say what would be written')
    a = ap.parse_args(argv)
    try:  # every file is read and checked before the first is written
        doc = campaign_files.load_campaign(a.campaign)
        recs = campaign_files.records(a.campaign)
        texts = {}
        for v in [v for v in TARGETS if v in doc['spec']['variants']]:
            dest = Path(a.config_dir) / f'{TARGETS[v]}.yaml'
            load = None if Path(a.config_dir) == DEFAULT_CONFIG_DIR else str(dest)
            try:
                texts[v] = installed_text(a.campaign, v, TARGETS[v], recs, load)
            except NoTune as exc:
                print(f'{v}: not installed: {exc}', file=sys.stderr)
    except (OSError, ValueError) as exc:
        ap.error(f'--campaign {a.campaign}: {exc}')
    for v, (text, seed) in texts.items():
        dest = Path(a.config_dir) / f'{TARGETS[v]}.yaml'
        # The tune's WOA history goes beside it: the shipped-set report plots its convergence.
        history = Path(a.campaign) / 'tunes' / v / f'seed{seed}.history.json'
        if not a.dry_run:
            atomic_write(dest, text)
            if history.is_file():
                atomic_write(dest.with_suffix('.history.json'), history.read_text())
        print(f"{'would write' if a.dry_run else 'wrote'} {dest}: {v} seed {seed}")
    return EXIT_OK


if __name__ == '__main__':
    from cylarm_common.exits import run_main
    run_main(main)
