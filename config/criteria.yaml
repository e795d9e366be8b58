# Pass criteria (quad_analysis/metrics.py reads this file). `quad report`, `quad run` and
# `quad campaign` judge a flight with the same functions:
#   no_collision      no obstacle or shaft wall touched (vehicle radius counted)
#   within_tolerance  the last state of the flight within the mission's tolerance of the goal
#   reached           the planner's `reached`: inside the tolerance and settled (< 0.1 m/s)
#   down_the_shaft    the flight ends inside the shaft, below its top (shaft missions only)
default: full

sets:
  full:                 # everything: what the tuned profile must meet under every preset
    default: [no_collision, within_tolerance, reached]
  paper:                # the paper's own criteria (section 6.2): the goal within 25 cm with no
                        # collision; in the well its figure shows the vehicle drifting above
                        # ground, so there it must pass down the shaft without touching the
                        # wall, and its terminal error is reported, not required
    default: [no_collision, within_tolerance]
    well: [no_collision, down_the_shaft]

# profile -> disturbance preset -> set; every other pair is judged by `default`
judged_by:
  paper: {paper: paper}
