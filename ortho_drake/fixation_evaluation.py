"""``python -m ortho_drake.fixation_evaluation [--data DIR]``: the fixation evaluation
(``ortho_drake.gaze.fixation_evaluation``, which holds it and documents its options) by the
short name a user types; nothing of its own."""

import sys

from ortho_drake.gaze.fixation_evaluation import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
