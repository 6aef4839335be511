"""Plant simulation: LTI processes with delay, the AMIGO batch, a nonlinear double tank."""
