"""clients/python/examples/follower.py, changed for the tests of `formation replay --external`
(tests/tests/python_client.rs): `--kp-times X` scales the follower's kp (a controller that
decides differently), `--die-at K` ends the program at tick K without a word (a crash).

    python3 tests/py/changed_follower.py RF2 --kp-times 1.5 --runtime-dir … --formation …
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "clients", "python", "examples"))
import follower  # noqa: E402


def main(argv):
    kp_times, die_at, rest = 1.0, None, []
    it = iter(argv)
    for a in it:
        if a == "--kp-times":
            kp_times = float(next(it))
        elif a == "--die-at":
            die_at = int(next(it))
        else:
            rest.append(a)
    init, step = follower.Follower.__init__, follower.Follower.step

    def changed_init(self, scenario, index):
        init(self, scenario, index)
        self.kp = self.kp * kp_times

    def changed_step(self, k, inputs):
        if k == die_at:
            os._exit(3)
        return step(self, k, inputs)

    follower.Follower.__init__ = changed_init
    follower.Follower.step = changed_step
    return follower.main(rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
