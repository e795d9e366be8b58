"""``quad campaign``: Monte Carlo over seeds, missions, profiles and disturbances (pure, no rclpy).

One run is the closed loop the graph flies, in-process from the pure cores
(:mod:`quad_campaign.runner`); runs go to Dask workers (:mod:`quad_campaign.execute`); the
results are ``runs.csv``, ``summary.json`` and figures (:mod:`quad_campaign.outputs`).
"""
