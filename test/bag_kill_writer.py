"""Child process for the SIGKILL tests: writes a bag with BagWriter until it is killed.

    python bag_kill_writer.py BAG_DIR CHUNK_SIZE COUNT

Writes hip_state messages i = 0, 1, ... (``bag_msgs.joint_state_cdr(i)``, log
time ``i`` ms).  With COUNT > 0 it writes COUNT messages, prints
``written COUNT pending P`` (P: messages still in the open chunk) and sleeps;
with COUNT = 0 it never stops and prints ``written N`` every 100 messages.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bag_msgs import JOINT_STATE, joint_state_cdr  # noqa: E402

from walker_sim.bag import BagWriter  # noqa: E402

T0 = 1_700_000_000_000_000_000


def main() -> None:
    bag_dir, chunk_size, count = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    payloads = [joint_state_cdr(i) for i in range(1000)]
    w = BagWriter(bag_dir, chunk_size=chunk_size)   # no 'with': the process dies without closing
    cid = w.add_topic("/hip_state", JOINT_STATE)
    i = 0
    while count == 0 or i < count:
        w.write(cid, payloads[i % 1000], T0 + i * 1_000_000, T0 + i * 1_000_000 - 1000)
        i += 1
        if count == 0 and i % 100 == 0:
            print(f"written {i}", flush=True)
    print(f"written {i} pending {w.pending_messages}", flush=True)
    while True:
        time.sleep(1)


if __name__ == "__main__":
    main()
