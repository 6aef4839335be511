(* A user program in IEC 61131-3 Structured Text, run by `type: st` (configs/runtime_demo_st.yaml).
   The same PI loop as the Python `pid_loop` program of configs/runtime_demo.yaml, built from
   the shipped library's PID: the first scan starts bumplessly in MANUAL from the present
   output, then AUTO. A TON pair blinks a lamp and a CTU counts the blinks. *)

PROGRAM PiLoop
VAR_INPUT
    pv : LREAL;             (* process value *)
    sp : LREAL;             (* setpoint *)
    u_start : LREAL;        (* the output's value before the first scan (bumpless start) *)
    dt : LREAL;             (* cycle time, s (written by the runtime) *)
END_VAR
VAR_OUTPUT
    u      : LREAL;         (* controller output *)
    lamp   : BOOL;
    blinks : INT;
END_VAR
VAR
    pi        : PID;
    on_timer  : TON;
    off_timer : TON;
    counter   : CTU;
    started   : BOOL := FALSE;
END_VAR

IF NOT started THEN
    pi(mode_req := 'MANUAL', u_man := u_start, r := sp, y := pv, K := 0.6, Ti := 7.1,
       u_min := -5.0, u_max := 5.0, dt := dt);
    started := TRUE;
ELSE
    pi(mode_req := 'AUTO', r := sp, y := pv, dt := dt);
END_IF;
u := pi.u;

(* blinker: 1 s on, 1 s off *)
on_timer(IN := NOT lamp AND NOT off_timer.Q, PT := T#1s);
off_timer(IN := lamp, PT := T#1s);
IF on_timer.Q THEN
    lamp := TRUE;
ELSIF off_timer.Q THEN
    lamp := FALSE;
END_IF;
counter(CU := lamp, R := FALSE, PV := 1000, CV => blinks);
END_PROGRAM
