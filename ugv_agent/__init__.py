"""The UGV agent: wheel-encoder drivers (``encoders``), differential-drive odometry
(``odometry``: THE v_x / a_x / omega_z estimator, live and batch), the plausibility gate in front
of it (``plausibility``: readings against the vehicle's envelope), the node publishing
``copa/<fleet>/ugv/<id>/motion`` at 50 Hz (``node``), its config (``config``) and the ``copa ugv``
command (``cli``). The loopback process helpers and the ``ugv_link_ms`` benchmark start the
simulator, so they live on that side (``sim.loopback``, ``experiments.bench_ugv``)."""
