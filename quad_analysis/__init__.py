"""quad_analysis: recorded runs as arrays, their metrics, reports, figures and comparisons.

Depends only on reading bags (:mod:`quad_bag`) and the domain types of :mod:`quad_msgs_py`:
no rclpy, no orchestration. ``quad report`` (:mod:`~quad_analysis.report`) and ``quad compare``
(:mod:`~quad_analysis.compare`) are its commands; :func:`~quad_analysis.analysis.analyse` turns a
bag into :class:`~quad_analysis.analysis.RunData` and :class:`~quad_analysis.analysis.RunMetrics`.
"""
