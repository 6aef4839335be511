(* Chirp: u = u0 + sign*A*sin(t*omega(t)), omega(t) rising linearly from 0 to
   2*pi*f_end, f_end = 1/(4*T_period) (Hansson et al., II-A.3, formula 3).
   Same behaviour as function_blocks/chirp.py (see its docstring): phi(t) =
   2*pi*f_end*t^2/T_c, T_c = chirp_length*T_period; done in the scan where t >= T_c
   (the last output is held); an invalid T_period or length gives done at once with u = u0. *)

FUNCTION_BLOCK Chirp
VAR_INPUT
    u0           : LREAL := 0.0;   (* operating point *)
    amplitude    : LREAL := 1.0;   (* A *)
    t_period     : LREAL;          (* T_period from the relay, s *)
    chirp_length : LREAL := 2.0;   (* T_c = chirp_length*T_period *)
    sign         : LREAL := 1.0;   (* +1 starts upwards, -1 downwards *)
    reset        : BOOL := FALSE;  (* TRUE: restart at t = 0 *)
    dt           : LREAL;          (* cycle time, s *)
END_VAR
VAR_OUTPUT
    u        : LREAL;  (* output *)
    t        : LREAL;  (* s since chirp start *)
    f        : LREAL;  (* instantaneous frequency, Hz *)
    phi      : LREAL;  (* phase, rad *)
    f_end    : LREAL;  (* 1/(4*T_period), Hz *)
    duration : LREAL;  (* T_c, s *)
    done     : BOOL;   (* t >= T_c (or invalid T_period / length) *)
END_VAR
VAR CONSTANT
    TWO_PI : LREAL := 6.283185307179586;
END_VAR
VAR
    started : BOOL;
END_VAR
VAR_TEMP
    ok : BOOL;
END_VAR

IF reset OR NOT started THEN
    started := TRUE;
    t := 0.0;
    done := FALSE;
    ok := t_period - t_period = 0.0 AND t_period > 0.0
          AND chirp_length - chirp_length = 0.0 AND chirp_length > 0.0;
    IF ok THEN
        f_end := 0.25 / t_period;
        duration := chirp_length * t_period;
    ELSE
        f_end := NAN_LREAL();
        duration := 0.0;
    END_IF;
    phi := 0.0;
    f := 0.0;
    IF NOT ok THEN
        done := TRUE;
        u := u0;
        RETURN;
    END_IF;
ELSE
    IF done THEN
        RETURN;
    END_IF;
    t := t + dt;
END_IF;
IF t >= duration * (1.0 - 1.0E-9) THEN  (* tolerate the rounding of a sum of dt *)
    done := TRUE;
    RETURN;
END_IF;
f := 2.0 * f_end * t / duration;
phi := TWO_PI * f_end * t * t / duration;
u := u0 + sign * amplitude * SIN(phi);
END_FUNCTION_BLOCK
