//! ESO, SMC, TSMC, LQR, LMPC and CBF safety filter.
