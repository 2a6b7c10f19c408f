"""Display delay on real rospy subscriber queues against paper Table III (needs ROS 1).

Starts a ROS master on a free port and one leader screen node per queue size (each callback
takes T_tx = 60 ms), publishes geometry_msgs/Twist at f_pub = 20 Hz and measures the time from
publication to the node's "shown" stamp.

Run:  python benchmarks/bench_ros_queue.py [--seconds 15]   (in a venv that sees rospy)
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time

import numpy as np
import rosgraph
import rospy
from geometry_msgs.msg import Twist, TwistStamped

PAPER = {1: 0.06, 10: 0.67, 20: 1.38, 30: 2.03, 40: 2.55, 50: 3.21}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    args = ap.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_IP="127.0.0.1")
    os.environ.update(ROS_MASTER_URI=env["ROS_MASTER_URI"], ROS_IP="127.0.0.1")
    procs = [
        subprocess.Popen(
            ["rosmaster", "--core", "-p", str(port)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        while not rosgraph.Master("/probe").is_online():
            time.sleep(0.2)
        for n in PAPER:
            procs.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "oisac.ros.leader_screen",
                        f"__name:=screen_q{n}",
                        f"_velocity_topic:=vel_q{n}",
                        f"_queue_size:={n}",
                        "_frame_time:=0.06",
                        "_publish_image:=false",
                    ],
                    env=env,
                )
            )
        rospy.init_node("queue_bench", anonymous=True, disable_signals=True)
        sent: dict[int, float] = {}
        delays: dict[int, list[float]] = {n: [] for n in PAPER}

        def cb(n: int):
            return lambda m: delays[n].append(m.header.stamp.to_sec() - sent[int(round(m.twist.linear.z))])

        subs = [rospy.Subscriber(f"/screen_q{n}/shown", TwistStamped, cb(n), queue_size=10000) for n in PAPER]
        pubs = [rospy.Publisher(f"/vel_q{n}", Twist, queue_size=10000) for n in PAPER]
        while any(p.get_num_connections() == 0 for p in pubs) or any(
            s.get_num_connections() == 0 for s in subs
        ):
            time.sleep(0.1)
        rate = rospy.Rate(20)
        for seq in range(int(args.seconds * 20)):
            msg = Twist()
            msg.linear.x, msg.linear.z = 0.1, float(seq)
            sent[seq] = rospy.get_time()
            for p in pubs:
                p.publish(msg)
            rate.sleep()
        time.sleep(4.0)
        print(
            f"rospy {rospy.__file__}; {args.seconds:.0f} s at 20 Hz; T_tx 60 ms; steady state = second half"
        )
        print("| N_q | mean delay (s) | paper (s) | difference |")
        print("|---|---|---|---|")
        for n, paper in PAPER.items():
            d = np.array(delays[n][len(delays[n]) // 2 :])
            print(f"| {n} | {d.mean():.3f} | {paper:.2f} | {d.mean() / paper - 1:+.0%} |")
    finally:
        for p in procs[::-1]:
            p.terminate()
            p.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
