"""The UGV agent: wheel-encoder drivers (``encoders``), differential-drive odometry
(``odometry``: THE v_x / a_x / omega_z estimator, live and batch), the node publishing
``copa/<fleet>/ugv/<id>/motion`` at 50 Hz (``node``), its config (``config``), the ``copa ugv``
command (``cli``), loopback process helpers (``loopback``) and the ``ugv_link_ms`` benchmark
(``bench``)."""
