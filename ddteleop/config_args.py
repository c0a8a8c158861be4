"""The configuration flags every process of a trial shares, and their forwarding to child processes.

``add_config_args`` declares them (``--config``, ``--set``, ``--condition``, ``--delay-ms`` ...), each
with a ``DDTELEOP_<NAME>`` environment default (compose sets them); ``config_from_args`` builds the
trial's ``Config`` from them (``ddteleop.config``); ``forwarded_config_argv`` gives the same sources
as command-line words for the launcher's, the study's and the sweep's child processes.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from services.common.conditions import CONDITIONS

ENV_PREFIX = "DDTELEOP_"


def _env(name: str):
    """A flag's default from the environment (DDTELEOP_<NAME>), as compose.yaml sets them."""
    return os.environ.get(ENV_PREFIX + name) or None


def add_config_args(p: argparse.ArgumentParser) -> None:
    """The configuration sources every process of a trial shares (see ddteleop.config).

    Each flag also reads its default from an environment variable, DDTELEOP_ and the flag's name
    (DDTELEOP_CONDITION, DDTELEOP_DELAY_MS, DDTELEOP_DURATION ...); a flag given wins.
    """
    g = p.add_argument_group("configuration (the paper's values are the defaults)")
    g.add_argument("--config", metavar="FILE", default=_env("CONFIG"), help="TOML file of parameters [DDTELEOP_CONFIG]")
    g.add_argument("--set", metavar="SECTION.FIELD=VALUE", action="append", default=[], dest="overrides",
                   help="override one parameter, e.g. --set dd.mu=20 (repeatable)")
    g.add_argument("--condition", choices=CONDITIONS, default=_env("CONDITION"),
                   help="experimental condition, Sec. 5.3 [DDTELEOP_CONDITION]")
    g.add_argument("--delay-ms", type=float, default=_env("DELAY_MS"), help="one-way delay of every master<->slave link, ms [DDTELEOP_DELAY_MS]")
    g.add_argument("--jitter-ms", type=float, default=_env("JITTER_MS"), help="jitter of every link, ms [DDTELEOP_JITTER_MS]")
    g.add_argument("--loss", type=float, default=_env("LOSS"), help="sample loss probability of every link, [0, 1) [DDTELEOP_LOSS]")
    g.add_argument("--subject", type=int, default=_env("SUBJECT"), help="emulated subject index; 0-11 are the study's 12 [DDTELEOP_SUBJECT]")
    g.add_argument("--seed", type=int, default=_env("SEED"), help="trial seed [DDTELEOP_SEED]")
    g.add_argument("--duration", type=float, dest="duration_s", default=_env("DURATION"),
                   help="trial length in s, instead of laps [DDTELEOP_DURATION]")
    g.add_argument("--laps", type=float, default=_env("LAPS"), help="laps of the path, default 1 [DDTELEOP_LAPS]")
    g.add_argument("--session", default=_env("SESSION"), help="the <session> of ddteleop/<session>/... keys [DDTELEOP_SESSION]")


def config_from_args(args):
    # imported here, not at the top: `ddteleop probe` (compose's healthcheck) imports this module
    # through the command line and must not load the configuration's services with it
    from .config import flag_overrides, load_config

    overrides = list(args.overrides) + flag_overrides(
        condition=args.condition, delay_ms=args.delay_ms, jitter_ms=args.jitter_ms, loss=args.loss,
        subject=args.subject, seed=args.seed, duration_s=args.duration_s, laps=args.laps, session=args.session)
    if args.duration_s is not None and args.laps is None:
        overrides.append("trial.laps=0")
    return load_config(args.config, overrides)


def forwarded_config_argv(args) -> list[str]:
    """The same configuration sources as command-line words, for child processes."""
    from .config import flag_overrides  # as in config_from_args

    argv = []
    if args.config:
        argv += ["--config", str(Path(args.config).resolve())]
    extra = flag_overrides(condition=args.condition, delay_ms=args.delay_ms, jitter_ms=args.jitter_ms, loss=args.loss,
                           subject=args.subject, seed=args.seed, duration_s=args.duration_s, laps=args.laps,
                           session=args.session)
    if args.duration_s is not None and args.laps is None:
        extra.append("trial.laps=0")
    for item in list(args.overrides) + extra:
        argv += ["--set", item]
    return argv
