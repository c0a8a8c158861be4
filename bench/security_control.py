"""The control of tests/test_security.py's intrusion: the same intruder on a plain trial.

    .venv/bin/python bench/security_control.py [--out DIR]

A plain ``ddteleop launch`` (3 s, nP, peer mode, no recorder) and the test's intruder (commands
10 cm off the path that claim to be the master's, numbered ahead of its own; its ``launcher/trial``
stop left out, which would end a plain trial) without any access control to stop it; then the
test's comparison of the slave's tip with a replay of the master's commands alone. Prints how many
of the intruder's commands the slave applied and how far its tip went from the replay: what the
secure test's 2 mm bound would have caught.
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

import numpy as np  # noqa: E402

import test_security as ts  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="keep the trial's files here (default: a temporary directory)")
    args = ap.parse_args(argv)
    ts.intrude = functools.partial(ts.intrude, stop=False)
    with tempfile.TemporaryDirectory(prefix="ddteleop-control-") as tmp:
        metrics, obs, sent = ts.trial(args.out or Path(tmp), "plain-intruded", None, intruder=True)
    real, replayed, missed = ts.replay_slave(obs, exclude=sent["keys"])
    apart = np.linalg.norm(real - replayed, axis=1)
    applied = {(f["command_seq"], f["command_t_ns"]) for _, f in obs.feedback.values()} & sent["keys"]
    print(f"plain trial, {sent['commands']} intruder commands: {len(applied)} applied by the slave; its tip "
          f"{apart.max() * 1e3:.1f} mm at most from the replay without them ({len(apart)} physics steps; "
          f"observer missed {missed['feedback']} feedback, {missed['commands']} applied commands); the slave's "
          f"bus dropped {metrics['services']['slave']['bus']['dropped']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
