"""decode_fast generates its builders on first use: threads decoding at once get them whole.

A robot decodes on its main loop and on its subscription callbacks at the same time; before
the codec held a lock, a robot's query reply and a share arriving together made one thread
see a builder's name before its function existed (KeyError '_fast_Share', issue 15's
128-robot runs).
"""

from __future__ import annotations

import subprocess
import sys

PROBE = """
import sys, threading
sys.setswitchinterval(1e-6)  # switch threads as often as possible
from tlswarm.wire.codec import decode_fast, encode
from tlswarm.wire.messages import Share, Status, Obs, Reading
here = (Reading(cell=(1, 2), free=True, labels=()),)
share = Share(tick=3, robot=1, cells=here, intent=((1, 2), (1, 3)))
obs = Obs(tick=2, robot=0, pose=(0.0, 0.0, 0.0), cell=(1, 1),
          readings=(Reading(cell=(1, 1), free=True, labels=("a",)),))
payloads = [(Share, encode(share)), (Obs, encode(obs))]
start = threading.Barrier(16)
errors = []
def work(k):
    cls, data = payloads[k % 2]
    start.wait()
    try:
        decode_fast(cls, data)
    except Exception as error:
        errors.append(repr(error))
threads = [threading.Thread(target=work, args=(k,)) for k in range(16)]
for t in threads: t.start()
for t in threads: t.join()
print(len(errors), errors[:1])
"""


def test_first_decodes_on_many_threads_at_once() -> None:
    for _ in range(6):
        done = subprocess.run(
            [sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=60, check=False
        )
        assert done.returncode == 0, done.stderr
        assert done.stdout.split()[0] == "0", done.stdout
