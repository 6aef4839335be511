(* PID: two-degree-of-freedom PID in ISA form with modes and bumpless transfer.
   Same behaviour as function_blocks/pid.py (see its docstring for the control law, the
   discretisation, the modes, the exact bumpless-transfer rule, the parameter and input
   checks); this source is its IEC 61131-3 form, scan by scan identical.

   Modes (mode_req): 'MANUAL' (u = u_man), 'AUTO' (the control law), 'TRACKING' (u =
   u_track), 'TUNING' (the autotuner drives u through u_track). u_man and u_track follow
   u while they are not the active source (the block writes them, like VAR_IN_OUT), so a
   mode change is bumpless. A changed parameter set is validated as a whole; an invalid
   set is rejected (the previous one stays) with param_error/param_reason.
   PLC-shaped differences: u_min/u_max default to -/+1.0E308 (IEC has no infinity
   literal; infinite limits may still be given), the cycle time is the input dt. *)

FUNCTION_BLOCK PID
VAR_INPUT
    mode_req     : STRING := 'AUTO';
    r            : LREAL;            (* setpoint *)
    y            : LREAL;            (* process value *)
    u_man        : LREAL;            (* operator output in MANUAL; tracks u otherwise *)
    u_track      : LREAL;            (* external output in TRACKING/TUNING; tracks u *)
    K            : LREAL := 1.0;     (* gain, >= 0 (sign through reverse) *)
    Ti           : LREAL := 0.0;     (* integral time, s; 0 or inf: no I action *)
    Td           : LREAL := 0.0;     (* derivative time, s; 0: no D action *)
    N            : LREAL := 10.0;    (* derivative filter: time constant Td/N *)
    b            : LREAL := 1.0;     (* setpoint weight of P *)
    c            : LREAL := 0.0;     (* setpoint weight of D *)
    Tt           : LREAL := 0.0;     (* tracking time, s; 0: default; inf: no anti-windup *)
    u_min        : LREAL := -1.0E308;
    u_max        : LREAL := 1.0E308;
    rate_limit   : LREAL := 0.0;     (* |du/dt| in AUTO; 0 or inf: none *)
    reverse      : BOOL := FALSE;    (* TRUE: e = y - r *)
    sensor_fault : BOOL := FALSE;    (* y is not to be trusted *)
    fault_action : STRING := 'hold'; (* 'hold' last u | 'safe': go to u_safe *)
    u_safe       : LREAL := 0.0;
    dt           : LREAL;            (* cycle time, s *)
END_VAR
VAR_OUTPUT
    u            : LREAL;            (* control signal, always finite, within limits *)
    mode         : STRING := 'AUTO'; (* active mode *)
    e            : LREAL;            (* error as acted on *)
    p            : LREAL;
    i            : LREAL;
    d            : LREAL;
    saturated    : BOOL;
    param_error  : BOOL;
    param_reason : STRING;
    input_error  : BOOL;
    input_reason : STRING;
END_VAR
VAR RETAIN
    xi : LREAL;                      (* integrator (I part, output units) *)
END_VAR
VAR
    xd : LREAL;  r_prev : LREAL;  y_prev : LREAL;  e_prev : LREAL;  aw_prev : LREAL;
    started : BOOL;  stale : BOOL;  mode_bad : BOOL;
    preason : STRING;
    (* raw parameter inputs at the last check *)
    checked : BOOL;
    K_seen : LREAL;  Ti_seen : LREAL;  Td_seen : LREAL;  N_seen : LREAL;  b_seen : LREAL;
    c_seen : LREAL;  Tt_seen : LREAL;  umin_seen : LREAL;  umax_seen : LREAL;
    rate_seen : LREAL;  rev_seen : BOOL;  faction_seen : STRING;  usafe_seen : LREAL;
    (* the parameters in force *)
    k_ : LREAL := 1.0;  ti_ : LREAL;  td_ : LREAL;  n_ : LREAL := 10.0;  b_ : LREAL := 1.0;
    c_ : LREAL;  tt_ : LREAL;  umin_ : LREAL := -1.0E308;  umax_ : LREAL := 1.0E308;
    rate_ : LREAL;  rev_ : BOOL;  faction_ : STRING := 'hold';  usafe_ : LREAL;
    (* derived *)
    ks : LREAL := 1.0;  ki : LREAL;  tt_eff : LREAL := 1.0E308;  aw_on : BOOL;
    h_c : LREAL := -1.0;  ad : LREAL;  bd : LREAL;  ar : LREAL;
END_VAR
VAR_TEMP
    h : LREAL;  ok : BOOL;  fault : BOOL;  auto : BOOL;  continuing : BOOL;
    prev_mode : STRING;  new_mode : STRING;
    has_target : BOOL;  target : LREAL;  v_old : LREAL;  p_old : LREAL;  d_old : LREAL;
    reason : STRING;  integral : BOOL;
    u_prev : LREAL;  u_new : LREAL;  v : LREAL;  src : LREAL;  src_ok : BOOL;
    first : BOOL;  stp : LREAL;  ee : LREAL;  pp : LREAL;  dd : LREAL;
END_VAR

(* step h: the scan's dt; NaN, negative or inf count as 0 (no integration) *)
IF dt > 0.0 AND dt - dt = 0.0 THEN
    h := dt;
ELSE
    h := 0.0;
END_IF;
IF h <> h_c THEN
    h_c := h;
    IF td_ > 0.0 AND h > 0.0 THEN
        ad := td_ / (td_ + n_ * h);
        bd := ks * n_ * ad;
    ELSE
        ad := 0.0;
        bd := 0.0;
    END_IF;
    IF aw_on AND h > 0.0 THEN
        ar := h / (tt_eff + h);
    ELSE
        ar := 0.0;
    END_IF;
END_IF;
fault := sensor_fault;
ok := r - r = 0.0 AND y - y = 0.0 AND NOT fault;

(* requested mode *)
prev_mode := mode;
IF mode_req = prev_mode OR mode_req = 'MANUAL' OR mode_req = 'AUTO'
        OR mode_req = 'TRACKING' OR mode_req = 'TUNING' THEN
    new_mode := mode_req;
    mode_bad := FALSE;
ELSE
    new_mode := prev_mode;
    mode_bad := TRUE;
END_IF;
auto := new_mode = 'AUTO';
continuing := auto AND prev_mode = 'AUTO' AND ok AND started AND NOT stale;

(* integrate the past interval with the parameters that were in force over it *)
IF continuing AND h > 0.0 THEN
    xi := xi + (ki * h * e_prev + ar * aw_prev);
END_IF;

(* parameter changes: validated as a whole, applied bumplessly *)
has_target := FALSE;
IF NOT checked OR K <> K_seen OR Ti <> Ti_seen OR Td <> Td_seen OR N <> N_seen
        OR b <> b_seen OR c <> c_seen OR Tt <> Tt_seen OR u_min <> umin_seen
        OR u_max <> umax_seen OR rate_limit <> rate_seen OR reverse <> rev_seen
        OR fault_action <> faction_seen OR u_safe <> usafe_seen THEN
    checked := TRUE;
    K_seen := K;  Ti_seen := Ti;  Td_seen := Td;  N_seen := N;  b_seen := b;  c_seen := c;
    Tt_seen := Tt;  umin_seen := u_min;  umax_seen := u_max;  rate_seen := rate_limit;
    rev_seen := reverse;  faction_seen := fault_action;  usafe_seen := u_safe;
    IF continuing THEN  (* the v the old parameters give in this scan *)
        p_old := ks * (b_ * r - y);
        IF td_ > 0.0 THEN
            IF h > 0.0 THEN
                d_old := ad * xd + bd * (c_ * (r - r_prev) - (y - y_prev));
            ELSE
                d_old := xd;
            END_IF;
        ELSE
            d_old := 0.0;
        END_IF;
        v_old := p_old + xi + d_old;
    END_IF;
    (* validate: '' if valid, else the reason naming the first bad parameter *)
    IF NOT (K - K = 0.0 AND K >= 0.0) THEN
        reason := CONCAT('K=', LREAL_TO_STRING(K),
                         ': must be finite and >= 0 (use reverse for the sign)');
    ELSIF NOT (Ti >= 0.0) THEN
        reason := CONCAT('Ti=', LREAL_TO_STRING(Ti),
                         ': must be >= 0 (0 or inf: no integral action)');
    ELSIF NOT (Td - Td = 0.0 AND Td >= 0.0) THEN
        reason := CONCAT('Td=', LREAL_TO_STRING(Td), ': must be finite and >= 0');
    ELSIF NOT (N - N = 0.0 AND N > 0.0) THEN
        reason := CONCAT('N=', LREAL_TO_STRING(N), ': must be finite and > 0');
    ELSIF NOT (b - b = 0.0 AND b >= 0.0) THEN
        reason := CONCAT('b=', LREAL_TO_STRING(b), ': must be finite and >= 0');
    ELSIF NOT (c - c = 0.0 AND c >= 0.0) THEN
        reason := CONCAT('c=', LREAL_TO_STRING(c), ': must be finite and >= 0');
    ELSIF NOT (Tt >= 0.0) THEN
        reason := CONCAT('Tt=', LREAL_TO_STRING(Tt),
                         ': must be >= 0 (0: default, inf: no anti-windup)');
    ELSIF u_min <> u_min OR u_max <> u_max OR u_min = INF_LREAL()
            OR u_max = -INF_LREAL() THEN
        reason := CONCAT('u_min=', LREAL_TO_STRING(u_min), ', u_max=',
                         LREAL_TO_STRING(u_max),
                         ': must not be NaN or the wrong infinity');
    ELSIF u_min > u_max THEN
        reason := CONCAT('u_min=', LREAL_TO_STRING(u_min), ' > u_max=',
                         LREAL_TO_STRING(u_max));
    ELSIF NOT (rate_limit >= 0.0) THEN
        reason := CONCAT('rate_limit=', LREAL_TO_STRING(rate_limit),
                         ': must be >= 0 (0 or inf: none)');
    ELSIF NOT (u_safe - u_safe = 0.0) THEN
        reason := CONCAT('u_safe=', LREAL_TO_STRING(u_safe), ': must be finite');
    ELSIF fault_action <> 'hold' AND fault_action <> 'safe' THEN
        reason := CONCAT('fault_action=$'', fault_action, '$': must be $'hold$' or $'safe$'');
    ELSE
        reason := '';
    END_IF;
    preason := reason;
    IF reason = '' THEN  (* accept the set as a whole *)
        k_ := K;  ti_ := Ti;  td_ := Td;  n_ := N;  b_ := b;  c_ := c;  tt_ := Tt;
        umin_ := u_min;  umax_ := u_max;  rate_ := rate_limit;  rev_ := reverse;
        faction_ := fault_action;  usafe_ := u_safe;
        IF rev_ THEN
            ks := -k_;
        ELSE
            ks := k_;
        END_IF;
        integral := ti_ > 0.0 AND ti_ - ti_ = 0.0;
        IF integral THEN
            ki := ks / ti_;
        ELSE
            ki := 0.0;
        END_IF;
        IF NOT integral THEN
            aw_on := FALSE;
            tt_eff := INF_LREAL();
        ELSIF tt_ > 0.0 THEN
            tt_eff := tt_;
            aw_on := tt_ - tt_ = 0.0;
        ELSIF td_ > 0.0 THEN
            tt_eff := SQRT(ti_ * td_);
            aw_on := TRUE;
        ELSE
            tt_eff := ti_;
            aw_on := TRUE;
        END_IF;
        h_c := h;
        IF td_ > 0.0 AND h > 0.0 THEN
            ad := td_ / (td_ + n_ * h);
            bd := ks * n_ * ad;
        ELSE
            ad := 0.0;
            bd := 0.0;
        END_IF;
        IF aw_on AND h > 0.0 THEN
            ar := h / (tt_eff + h);
        ELSE
            ar := 0.0;
        END_IF;
        IF continuing THEN
            has_target := TRUE;
            target := v_old;
        END_IF;
    END_IF;
END_IF;
IF mode_bad THEN
    param_error := TRUE;
    IF preason <> '' THEN
        param_reason := preason;
    ELSE
        param_reason := CONCAT('mode_req=$'', mode_req,
            '$': not one of ($'MANUAL$', $'AUTO$', $'TRACKING$', $'TUNING$')');
    END_IF;
ELSE
    param_error := preason <> '';
    param_reason := preason;
END_IF;

u_prev := u;
first := NOT started;

IF ok THEN
    IF NOT started OR stale THEN
        r_prev := r;
        y_prev := y;
        started := TRUE;
        IF stale AND auto THEN
            has_target := TRUE;
            target := u_prev;
        END_IF;
        stale := FALSE;
    END_IF;
    pp := ks * (b_ * r - y);
    IF td_ > 0.0 THEN
        IF h > 0.0 THEN
            dd := ad * xd + bd * (c_ * (r - r_prev) - (y - y_prev));
        ELSE
            dd := xd;
        END_IF;
    ELSE
        dd := 0.0;
    END_IF;
    IF h > 0.0 THEN
        xd := dd;
        r_prev := r;
        y_prev := y;
    END_IF;
    p := pp;
    d := dd;
    ee := r - y;
    e_prev := ee;
    IF rev_ THEN
        e := -ee;
    ELSE
        e := ee;
    END_IF;
ELSE
    stale := TRUE;
    pp := 0.0;
    dd := 0.0;
END_IF;

IF auto THEN
    IF prev_mode <> 'AUTO' THEN
        has_target := TRUE;
        target := u_prev;
    END_IF;
    IF NOT ok THEN  (* hold (or safe value), integrator and D frozen *)
        input_error := TRUE;
        IF fault THEN
            input_reason := 'sensor_fault';
        ELSE
            input_reason := 'r or y not finite';
        END_IF;
        IF faction_ = 'safe' THEN
            u_new := usafe_;
        ELSE
            u_new := u_prev;
        END_IF;
        u_new := LIMIT(umin_, u_new, umax_);
        aw_prev := 0.0;
        saturated := FALSE;
    ELSE
        IF has_target THEN
            xi := target - pp - dd;
            v := target;
        ELSE
            v := pp + xi + dd;
        END_IF;
        IF v - v <> 0.0 THEN  (* overflow *)
            input_error := TRUE;
            input_reason := 'controller output not finite (overflow)';
            u_new := LIMIT(umin_, u_prev, umax_);
            aw_prev := 0.0;
            stale := TRUE;
            saturated := TRUE;
        ELSE
            input_error := FALSE;
            input_reason := '';
            u_new := LIMIT(umin_, v, umax_);
            IF rate_ > 0.0 AND rate_ - rate_ = 0.0 AND NOT first THEN
                stp := rate_ * h;
                IF u_new > u_prev + stp THEN
                    u_new := u_prev + stp;
                ELSIF u_new < u_prev - stp THEN
                    u_new := u_prev - stp;
                END_IF;
            END_IF;
            aw_prev := u_new - v;
            saturated := u_new <> v;
            i := xi;
        END_IF;
    END_IF;
ELSE  (* MANUAL, TRACKING, TUNING: the output follows its source, the integrator tracks *)
    IF new_mode = 'MANUAL' THEN
        src := u_man;
    ELSE
        src := u_track;
    END_IF;
    src_ok := src - src = 0.0;
    IF src_ok THEN
        u_new := LIMIT(umin_, src, umax_);
        saturated := u_new <> src;
    ELSE
        u_new := LIMIT(umin_, u_prev, umax_);
        saturated := FALSE;
    END_IF;
    IF ok THEN
        xi := u_new - pp - dd;
        i := xi;
    END_IF;
    aw_prev := 0.0;
    IF NOT src_ok THEN
        input_error := TRUE;
        IF new_mode = 'MANUAL' THEN
            input_reason := 'u_man not finite';
        ELSE
            input_reason := 'u_track not finite';
        END_IF;
    ELSIF NOT ok THEN
        input_error := TRUE;
        IF fault THEN
            input_reason := 'sensor_fault';
        ELSE
            input_reason := 'r or y not finite';
        END_IF;
    ELSE
        input_error := FALSE;
        input_reason := '';
    END_IF;
END_IF;

(* publish u and the mode; the inactive output sources track u (bumpless) *)
u := u_new;
mode := new_mode;
IF new_mode <> 'MANUAL' THEN
    u_man := u_new;
END_IF;
IF new_mode <> 'TRACKING' AND new_mode <> 'TUNING' THEN
    u_track := u_new;
END_IF;
END_FUNCTION_BLOCK
