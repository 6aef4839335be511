(* Relay: asymmetric hysteresis relay with exponential start (Hansson et al., II-A.2).
   u in {u0 - gamma*amp_eff, u0 + amp_eff}, switching on the deviation of the filtered
   measurement from the drift-following reference y0 + drift*t.
   Same behaviour as function_blocks/relay.py (see its docstring). PLC-shaped: the switch
   times are kept in a fixed array of RELAY_MAX_SWITCHES entries; later switches are still
   counted (switches, t_period, done) but their times are not stored (times_full = TRUE). *)

FUNCTION_BLOCK Relay
VAR_INPUT
    y          : LREAL;              (* filtered measurement (switch timing) *)
    y0         : LREAL := 0.0;       (* reference at relay time t = 0 *)
    drift      : LREAL := 0.0;       (* a: y_ref(t) = y0 + a*t *)
    hysteresis : LREAL := 0.0;       (* eps >= 0, absolute (y units) *)
    u0         : LREAL := 0.0;       (* operating point *)
    amplitude  : LREAL := 1.0;       (* du > 0 *)
    gamma      : LREAL := 2.0;       (* asymmetry: low level u0 - gamma*du *)
    direction  : STRING := 'direct'; (* 'direct' (K > 0) or 'reverse' (K < 0) *)
    n_switches : DINT := 2;          (* done after this many switches *)
    ramp_time  : LREAL := 0.0;       (* T_r: time from A0 to du; <= 0 or NaN: no ramp *)
    ramp_start : LREAL := 0.015625;  (* A0/du = 1/64 *)
    start_level : DINT := 1;         (* +1: the ramp goes to the high level first, -1: low *)
    y_raw      : LREAL;              (* unfiltered measurement (the ramp's hit; no NaN
                                        default in IEC: wire it when hit_samples >= 1) *)
    hit_samples : DINT := 0;         (* m >= 1: the ramp's hit is y_raw beyond eps for m
                                        consecutive valid samples; <= 0: the switching
                                        condition on y *)
    reset      : BOOL := FALSE;      (* TRUE: restart at t = 0 with the ramp *)
    dt         : LREAL;              (* cycle time, s *)
END_VAR
VAR_OUTPUT
    u            : LREAL;            (* relay output *)
    level        : DINT := 1;        (* +1 high, -1 low (the ramp has start_level's) *)
    ramping      : BOOL;             (* still on the exponential start *)
    ramp_held    : BOOL;             (* the ramp's hit holds the amplitude *)
    t_hit        : LREAL;            (* s from relay start of the first hit; NaN: none *)
    amp_eff      : LREAL;            (* du_eff (= du unless the ramp was cut short) *)
    relay_high   : LREAL;            (* u0 + du_eff *)
    relay_low    : LREAL;            (* u0 - gamma*du_eff *)
    switches     : DINT;             (* level changes so far *)
    switch_times : ARRAY[1..RELAY_MAX_SWITCHES] OF LREAL;  (* s from relay start *)
    times_full   : BOOL;             (* more switches than RELAY_MAX_SWITCHES *)
    t_period     : LREAL;            (* longest interval between subsequent switches *)
    deviation    : LREAL;            (* s*(y - y_ref(t)) *)
    t            : LREAL;            (* s since relay start *)
    done         : BOOL;             (* switches >= n_switches *)
END_VAR
VAR CONSTANT
    RELAY_MAX_SWITCHES : DINT := 64;
END_VAR
VAR
    started     : BOOL;
    amp_applied : LREAL;
    t_last      : LREAL;             (* time of the previous switch *)
    t_ramp      : LREAL;             (* the ramp's clock: stands still while held *)
    hit_count   : DINT;              (* consecutive valid y_raw on the other side *)
END_VAR
VAR_TEMP
    s   : LREAL;
    dev : LREAL;
    a   : LREAL;
    gap : LREAL;
    new_level : DINT;
    switched  : BOOL;
    dt_now    : LREAL;
    dev_raw   : LREAL;
    beyond    : BOOL;
END_VAR

IF reset OR NOT started THEN
    IF NOT started THEN
        deviation := NAN_LREAL();
    END_IF;
    started := TRUE;
    t := 0.0;
    switches := 0;
    times_full := FALSE;
    t_period := NAN_LREAL();
    done := FALSE;
    IF start_level < 0 THEN
        level := -1;
    ELSE
        level := 1;
    END_IF;
    amp_eff := amplitude;
    ramping := ramp_time > 0.0 AND ramp_start < 1.0;
    amp_applied := 0.0;
    t_ramp := 0.0;
    ramp_held := FALSE;
    t_hit := NAN_LREAL();
    hit_count := 0;
    dt_now := 0.0;
ELSE
    dt_now := dt;
END_IF;
t := t + dt_now;
IF direction = 'reverse' THEN
    s := -1.0;
ELSE
    s := 1.0;
END_IF;
IF ramping AND hit_samples >= 1 THEN
    (* the ramp's hit: m consecutive valid raw samples beyond eps hold the ramp, m back
       inside release it; a non-finite y_raw neither counts nor resets the count *)
    dev_raw := s * (y_raw - y0 - drift * t);
    IF dev_raw - dev_raw = 0.0 THEN
        beyond := DINT_TO_LREAL(level) * dev_raw > hysteresis;
        IF beyond <> ramp_held THEN
            hit_count := hit_count + 1;
            IF hit_count >= hit_samples THEN
                ramp_held := beyond;
                hit_count := 0;
                IF beyond AND t_hit <> t_hit THEN
                    t_hit := t;
                END_IF;
            END_IF;
        ELSE
            hit_count := 0;
        END_IF;
    END_IF;
END_IF;
IF ramping AND NOT ramp_held THEN
    t_ramp := t_ramp + dt_now;
END_IF;
switched := FALSE;
IF y - y = 0.0 THEN  (* finite y: a switching decision *)
    dev := s * (y - y0 - drift * t);
    deviation := dev;
    IF level > 0 AND dev > hysteresis THEN
        new_level := -1;
        switched := TRUE;
    ELSIF level < 0 AND dev < -hysteresis THEN
        new_level := 1;
        switched := TRUE;
    END_IF;
    IF switched THEN
        IF ramping THEN
            ramping := FALSE;
            ramp_held := FALSE;
            (* the amplitude applied so far; A(0) if the very first scan triggers *)
            IF amp_applied > 0.0 THEN
                a := amp_applied;
            ELSIF ramp_time > 0.0 AND ramp_start > 0.0 AND ramp_start < 1.0 THEN
                a := amplitude * EXPT(ramp_start, 1.0);  (* A(0) = du*r0 *)
            ELSE
                a := amplitude;
            END_IF;
            amp_eff := MIN(amplitude, a);
        END_IF;
        level := new_level;
        switches := switches + 1;
        IF switches <= RELAY_MAX_SWITCHES THEN
            switch_times[switches] := t;
        ELSE
            times_full := TRUE;
        END_IF;
        IF switches >= 2 THEN
            gap := t - t_last;
            IF t_period <> t_period OR gap > t_period THEN
                t_period := gap;
            END_IF;
        END_IF;
        t_last := t;
        IF switches >= n_switches THEN
            done := TRUE;
        END_IF;
    END_IF;
END_IF;
IF ramping THEN
    (* A(t) = du*r0^(1 - t/T_r) for t < T_r, du afterwards *)
    IF ramp_time > 0.0 AND t_ramp < ramp_time AND ramp_start > 0.0 AND ramp_start < 1.0 THEN
        a := amplitude * EXPT(ramp_start, 1.0 - t_ramp / ramp_time);
    ELSE
        a := amplitude;
    END_IF;
    IF a >= amplitude THEN
        ramping := FALSE;
        ramp_held := FALSE;
    END_IF;
    amp_applied := a;
    IF level > 0 THEN
        u := u0 + a;
    ELSE
        u := u0 - gamma * a;
    END_IF;
    amp_eff := amplitude;
END_IF;
relay_high := u0 + amp_eff;
relay_low := u0 - gamma * amp_eff;
IF NOT ramping THEN
    IF level > 0 THEN
        u := relay_high;
    ELSE
        u := relay_low;
    END_IF;
END_IF;
END_FUNCTION_BLOCK
