"""The program types a configuration names: the autotune session and experiment, the
demo programs (setpoint, pid_loop, blink, ...), and the session's report and figures."""

__all__: list[str] = []
