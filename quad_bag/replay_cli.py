"""``quad replay BAG ...``: the command (see :mod:`quad_bag.replay` for what it does).

Arguments and the bag are checked before rclpy is imported: a bad bag fails fast.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import quad_bag
from quad_bag import replay

__all__ = [
    "main",
]


def main(argv: Sequence[str]) -> int:
    try:
        options = replay.parse_options(argv)
        info = quad_bag.bag_info(options.bag)
        chosen = replay.selected_topics(info, options)
    except quad_bag.BagError as exc:
        print(f"quad replay: {exc}", file=sys.stderr)
        return 2
    if info.partial:
        print(
            f"quad replay: {info.path} is partial ({info.partial_reason}); playing what is there",
            file=sys.stderr,
        )
    from quad_bag import replay_node

    return replay_node.run(options, info, chosen)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
