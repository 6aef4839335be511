(* Autotuner: the next-generation relay experiment IDLE -> NOISE -> RELAY -> CHIRP -> DONE
   (or ABORT), Hansson et al., II-A. Same behaviour as function_blocks/sequencer.py (see
   its docstring: noise phase, drift-following reference, hysteresis, relay with
   exponential start, first level, crossing N+1 or the chirp from switch N, chirp,
   predicted remaining time, every ABORT reason).

   PLC-shaped differences from the Python block:
   - The design is given as n_switches and chirp_length (Rel2Ch2 = 2, 2.0) or relauto
     (RelAuto) instead of a string; ramp_from_noise = TRUE is the Python ramp_time = NaN
     (the duration of noise_samples scans); a NaN ramp_time also means that.
     chirp_amplitude <= 0 or NaN: the relay's amplitude. Limits default to -/+1.0E308 and
     auto_time_limit to NO_LIMIT = 1.0E308, "none" (no NaN/infinity literal in IEC).
   - The announcements (Python meta predictions) are arrays: pred_event (0 relay start,
     k switch k), pred_at_s, pred_end_s, n_pred entries.
   - The experiment record is fixed-size arrays: rec_t, rec_u, rec_y, rec_yf, rec_phase
     (1 NOISE, 2 RELAY, 3 CHIRP) with rec_n samples, at most AT_CAPACITY; a full record
     ends the experiment with ABORT 'experiment record full'. At most AT_MAX_BAD indices of
     non-finite samples are kept (bad_index, 0-based like the Python list), more -> ABORT.
   - Abort reasons say the same, numbers printed by LREAL_TO_STRING.
   - The cycle time is the input dt (s). *)

FUNCTION_BLOCK Autotuner
VAR_INPUT
    start             : BOOL;            (* rising edge starts an experiment *)
    abort             : BOOL;            (* operator abort (level); blocks a start *)
    y                 : LREAL;           (* measurement latched this scan *)
    sensor_fault      : BOOL;            (* TRUE -> ABORT *)
    u0                : LREAL;           (* controller output at the start = operating point *)
    n_switches        : DINT := 2;       (* design: relay switches (RelN) *)
    chirp_length      : LREAL := 2.0;    (* design: chirp length / T_period (ChX) *)
    relay_amplitude   : LREAL := 1.0;    (* du *)
    gamma             : LREAL := 2.0;    (* low level u0 - gamma*du *)
    hysteresis_factor : LREAL := 3.0;    (* eps = k*sigma_eta *)
    x                 : LREAL := 0.01;   (* low-pass sigma_des^2/sigma_eta^2 *)
    noise_samples     : DINT := 100;     (* valid samples of the noise phase *)
    direction         : STRING := 'direct';  (* or 'reverse' *)
    y_min             : LREAL := -1.0E308;   (* y outside -> ABORT *)
    y_max             : LREAL := 1.0E308;
    timeout           : LREAL := 1.0E308;    (* s of experiment time -> ABORT *)
    ramp_from_noise   : BOOL := TRUE;    (* ramp time = the noise phase's duration *)
    ramp_time         : LREAL := 0.0;    (* else: exponential start A0 -> du; <= 0: none *)
    ramp_start        : LREAL := 0.015625;   (* A0/du = 1/64 *)
    ramp_hit_samples  : DINT := 0;       (* m >= 1: the ramp's hit on the raw deviation,
                                            m consecutive samples beyond eps; 0: on the
                                            low-passed signal (the switching condition) *)
    min_hysteresis    : LREAL := 0.0;    (* eps >= this, always *)
    max_bad_samples   : DINT := 3;       (* consecutive NaN/inf y tolerated (held) *)
    chirp_amplitude   : LREAL := 0.0;    (* <= 0 or NaN: the relay's du_eff *)
    noise_min         : DINT := 30;      (* >= 3: statistical stop of the noise phase;
                                            <= 0: fixed length noise_samples *)
    first_level       : STRING := 'auto';    (* 'high', 'low' or 'auto' (high; low when
                                                the chirp starts at an even switch N) *)
    chirp_at          : STRING := 'crossing';  (* chirp from crossing N+1, or 'switch' N *)
    relauto           : BOOL := FALSE;   (* design RelAuto *)
    certain           : BOOL := FALSE;   (* RelAuto: the worker reports the model certain *)
    auto_max_switches : DINT := 6;       (* RelAuto: DONE at crossing max + 1 *)
    auto_time_limit   : LREAL := 1.0E308;    (* RelAuto: s (NaN or NO_LIMIT: none) *)
    u_min             : LREAL := -1.0E308;   (* output clamp *)
    u_max             : LREAL := 1.0E308;
    dt                : LREAL;           (* cycle time, s *)
END_VAR
VAR_OUTPUT
    u            : LREAL;
    active       : BOOL;
    phase        : STRING := 'IDLE';     (* IDLE NOISE RELAY CHIRP DONE ABORT *)
    done         : BOOL;
    aborted      : BOOL;
    abort_reason : STRING;
    switches     : DINT;
    t_period     : LREAL;
    remaining_s  : LREAL;
    elapsed_s    : LREAL;
    y0           : LREAL;
    noise_sigma  : LREAL;
    drift        : LREAL;
    hysteresis   : LREAL;
    relay_high   : LREAL;
    relay_low    : LREAL;
    noise_free   : BOOL;
    bad_samples  : DINT;
    expected_end_s : LREAL;          (* announced end of the experiment, s from the start *)
    checkpoint   : DINT;             (* RelAuto: complete RelK records so far (K) *)
    auto_stop    : STRING;           (* RelAuto: why it ended *)
    noise_samples_used : DINT;       (* valid samples of the noise phase *)
    sigma_samples : DINT;            (* valid samples sigma_eta was estimated on *)
    n_pred       : DINT;             (* announcements *)
    pred_event   : ARRAY[1..AT_MAX_PRED] OF DINT;   (* 0 relay start, k switch k *)
    pred_at_s    : ARRAY[1..AT_MAX_PRED] OF LREAL;
    pred_end_s   : ARRAY[1..AT_MAX_PRED] OF LREAL;
    (* the experiment record, handed to the identification worker *)
    rec_n        : DINT;
    rec_t        : ARRAY[1..AT_CAPACITY] OF LREAL;
    rec_u        : ARRAY[1..AT_CAPACITY] OF LREAL;
    rec_y        : ARRAY[1..AT_CAPACITY] OF LREAL;
    rec_yf       : ARRAY[1..AT_CAPACITY] OF LREAL;
    rec_phase    : ARRAY[1..AT_CAPACITY] OF SINT;
    n_sw_times   : DINT;
    sw_times     : ARRAY[1..AT_MAX_TIMES] OF LREAL;  (* RelAuto: every crossing *)
    n_bad        : DINT;
    bad_index    : ARRAY[1..AT_MAX_BAD] OF DINT;
    t_end_crossing : LREAL;
    t_relay      : LREAL;
    t_chirp      : LREAL;
    ramp_used    : LREAL;
    drift_raw    : LREAL;
    drift_diff   : LREAL;
    relay_amp_eff  : LREAL;
    chirp_duration : LREAL;
    chirp_amp      : LREAL;
    chirp_f_end    : LREAL;
    t1_drive       : LREAL;          (* the first level's drive up to switch 1, as the time
                                        of a step to its final amplitude *)
    t_ramp_hit     : LREAL;          (* relay time of the ramp's first hit; NaN: none *)
END_VAR
VAR CONSTANT
    AT_CAPACITY     : DINT := 30000;  (* samples in the record (h = 0.1 s: 50 min) *)
    AT_MAX_SWITCHES : DINT := 63;     (* n_switches + 1 <= RELAY_MAX_SWITCHES (64) *)
    AT_MAX_BAD      : DINT := 1000;   (* recorded indices of non-finite samples *)
    AT_MAX_TIMES    : DINT := 64;     (* switch/crossing times kept *)
    AT_MAX_PRED     : DINT := 70;     (* announcements kept *)
    SW1_LOW_FACTOR  : LREAL := 1.5;   (* predicted low level after switch 1 = this*t1_eff *)
    SW1_RAMP_SHARE  : LREAL := 0.8;   (* t1_eff = t1 - this*(t1 - t1_drive) *)
    SW1_GAMMA_REF   : LREAL := 2.0;   (* the gamma SW1_LOW_FACTOR was measured at *)
    DRIFT_CLEAR     : LREAL := 1.0;   (* noise phase may end when |a|/se <= 1 ... *)
    DRIFT_KNOWN     : LREAL := 10.0;  (* ... or >= 10 *)
    NO_LIMIT        : LREAL := 1.0E308;
    NOISE_FREE_REL  : LREAL := 1.0E-9;
    NOISE_FREE_HYST : LREAL := 1.0E-3;
    DRIFT_SIGNIFICANCE : LREAL := 3.0;
    P_NOISE : SINT := 1;
    P_RELAY : SINT := 2;
    P_CHIRP : SINT := 3;
END_VAR
VAR
    est   : VarianceEstimator;
    lp    : LowPass;
    relay : Relay;
    chirp : Chirp;
    start_prev  : BOOL;
    n_sw        : DINT := 2;
    n_end       : DINT := 1;     (* relay crossings after switch N: 1, or 0 (chirp at N) *)
    lvl0        : DINT := 1;     (* the relay's first level: +1 high, -1 low *)
    ch_len      : LREAL;
    u_op        : LREAL;
    relay_fresh : BOOL;
    est_fresh   : BOOL;
    lp_fresh    : BOOL;
    lp_sigma    : LREAL := 1.0;
    bad_consec  : DINT;
    pred_next   : LREAL;
    pred_end    : LREAL;
    ch_sign     : LREAL := 1.0;
    rec_full    : BOOL;
    (* parameters latched where the Python block latches them into its sub-blocks *)
    x_lp        : LREAL := 0.01;
    n_ready_l   : DINT := 100;
    r_amp       : LREAL := 1.0;
    r_gamma     : LREAL := 2.0;
    r_dir       : STRING := 'direct';
    r_ramp_start : LREAL := 0.015625;
    r_hit_samples : DINT;
    drive_first  : LREAL;
END_VAR
VAR_TEMP
    edge : BOOL;  t : LREAL;  ok : BOOL;  yf : LREAL;  nan : LREAL;  problem : STRING;
    stopping : BOOL;  stop_phase : STRING;  stop_reason : STRING;
    (* relay entry *)
    sigma : LREAL;  a : LREAL;  se : LREAL;  t_mid : LREAL;  scale : LREAL;  eps : LREAL;
    tr : LREAL;
    (* relay scan *)
    dt_rel : LREAL;  trel : LREAL;  ref : LREAL;  y_lp : LREAL;  fresh : BOOL;
    n_before : DINT;  amp : LREAL;  y_raw_now : LREAL;  full : LREAL;  uc : LREAL;  rec_phase_now : SINT;
    (* prediction *)
    c : DINT;  k : DINT;  d_low : LREAL;  d_high : LREAL;  d : LREAL;  tp : LREAL;
    t_last : LREAL;  t_next : LREAL;  first : BOOL;
    settled : BOOL;  z : LREAL;  gap : LREAL;  nsw : DINT;  reason : STRING;
    tl : LREAL;  end_s : LREAL;  switched : BOOL;  announce : BOOL;
END_VAR

nan := NAN_LREAL();
edge := start AND NOT start_prev;
start_prev := start;
IF NOT active THEN
    IF edge AND NOT abort THEN
        (* begin: reset the outputs and the record, check the parameters *)
        done := FALSE;
        aborted := FALSE;
        abort_reason := '';
        elapsed_s := 0.0;
        switches := 0;
        bad_samples := 0;
        bad_consec := 0;
        t_period := nan;  remaining_s := nan;  y0 := nan;  noise_sigma := nan;
        drift := nan;  hysteresis := nan;  relay_high := nan;  relay_low := nan;
        t_relay := nan;  t_chirp := nan;  ramp_used := nan;  pred_next := nan;
        t1_drive := nan;  t_ramp_hit := nan;
        pred_end := nan;  drift_raw := nan;  drift_diff := nan;  t_end_crossing := nan;
        noise_free := FALSE;
        rec_n := 0;  n_sw_times := 0;  n_bad := 0;  rec_full := FALSE;
        relay_amp_eff := nan;  chirp_duration := 0.0;  chirp_amp := 0.0;
        chirp_f_end := nan;
        n_pred := 0;  auto_stop := '';  checkpoint := 0;  expected_end_s := nan;
        noise_samples_used := 0;
        sigma_samples := 0;
        IF relauto THEN
            n_sw := 1;
            ch_len := 0.0;
        ELSE
            n_sw := n_switches;
            ch_len := chirp_length;
        END_IF;
        IF relauto AND auto_max_switches < 1 THEN
            problem := CONCAT('auto_max_switches must be an int >= 1, got ',
                              DINT_TO_STRING(auto_max_switches));
        ELSIF relauto AND auto_max_switches > AT_MAX_SWITCHES THEN
            problem := CONCAT('auto_max_switches: at most ', DINT_TO_STRING(AT_MAX_SWITCHES),
                              ', got ', DINT_TO_STRING(auto_max_switches));
        ELSIF relauto THEN
            n_sw := auto_max_switches;
            problem := '';
        ELSIF n_switches < 1 THEN
            problem := CONCAT('invalid design: switches must be >= 1, got ',
                              DINT_TO_STRING(n_switches));
        ELSIF n_switches > AT_MAX_SWITCHES THEN
            problem := CONCAT('invalid design: at most ', DINT_TO_STRING(AT_MAX_SWITCHES),
                              ' switches, got ', DINT_TO_STRING(n_switches));
        ELSIF NOT (chirp_length - chirp_length = 0.0 AND chirp_length >= 0.0) THEN
            problem := CONCAT('invalid design: chirp_length must be finite and >= 0, got ',
                              LREAL_TO_STRING(chirp_length));
        ELSIF chirp_length > 0.0 AND n_switches < 2 THEN
            problem := 'invalid design: a chirp needs T_period, i.e. at least 2 relay switches';
        ELSE
            problem := '';
        END_IF;
        IF problem <> '' THEN
            problem := problem;  (* the design's problem stands *)
        ELSIF first_level <> 'auto' AND first_level <> 'high' AND first_level <> 'low' THEN
            problem := CONCAT('first_level must be $'auto$', $'high$' or $'low$', got $'',
                              CONCAT(first_level, '$''));
        ELSIF chirp_at <> 'switch' AND chirp_at <> 'crossing' THEN
            problem := CONCAT('chirp_at must be $'switch$' or $'crossing$', got $'',
                              CONCAT(chirp_at, '$''));
        END_IF;
        IF problem = '' THEN  (* the relay's end and first level (kept on an error) *)
            IF NOT relauto AND chirp_length > 0.0 AND chirp_at = 'switch' THEN
                n_end := 0;
            ELSE
                n_end := 1;
            END_IF;
            IF first_level = 'low' THEN
                lvl0 := -1;
            ELSIF first_level = 'auto' AND n_end = 0 AND n_sw MOD 2 = 0 THEN
                lvl0 := -1;  (* the level before the chirp (after switch N - 1) is high *)
            ELSE
                lvl0 := 1;
            END_IF;
        END_IF;
        IF problem <> '' THEN
            problem := problem;  (* the design's problem stands *)
        ELSIF NOT (u0 - u0 = 0.0) THEN
            problem := CONCAT('u0 must be finite, got ', LREAL_TO_STRING(u0));
        ELSIF NOT (relay_amplitude - relay_amplitude = 0.0 AND relay_amplitude > 0.0) THEN
            problem := CONCAT('relay_amplitude must be finite and > 0, got ',
                              LREAL_TO_STRING(relay_amplitude));
        ELSIF NOT (gamma - gamma = 0.0 AND gamma > 0.0) THEN
            problem := CONCAT('gamma must be finite and > 0, got ', LREAL_TO_STRING(gamma));
        ELSIF NOT (hysteresis_factor - hysteresis_factor = 0.0
                   AND hysteresis_factor >= 0.0) THEN
            problem := CONCAT('hysteresis_factor must be finite and >= 0, got ',
                              LREAL_TO_STRING(hysteresis_factor));
        ELSIF noise_samples < 3 THEN
            problem := CONCAT('noise_samples must be an int >= 3, got ',
                              DINT_TO_STRING(noise_samples));
        ELSIF NOT (noise_min <= 0 OR noise_min >= 3) THEN
            problem := CONCAT('noise_min must be an int, <= 0 (fixed length) or >= 3, got ',
                              DINT_TO_STRING(noise_min));
        ELSIF auto_time_limit <= 0.0 THEN
            problem := CONCAT('auto_time_limit must be NaN (none) or > 0, got ',
                              LREAL_TO_STRING(auto_time_limit));
        ELSIF direction <> 'direct' AND direction <> 'reverse' THEN
            problem := CONCAT('direction must be $'direct$' or $'reverse$', got $'',
                              CONCAT(direction, '$''));
        ELSIF NOT (y_min < y_max) THEN
            problem := CONCAT('need y_min < y_max, got [', LREAL_TO_STRING(y_min), ', ',
                              LREAL_TO_STRING(y_max), ']');
        ELSIF NOT (timeout > 0.0) THEN
            problem := CONCAT('timeout must be > 0, got ', LREAL_TO_STRING(timeout));
        ELSIF NOT (u_min <= u0 AND u0 <= u_max) THEN
            problem := CONCAT('need u_min <= u0 <= u_max, got ', LREAL_TO_STRING(u_min),
                              ' <= ', LREAL_TO_STRING(u0), ' <= ', LREAL_TO_STRING(u_max));
        ELSIF max_bad_samples < 0 THEN
            problem := CONCAT('max_bad_samples must be an int >= 0, got ',
                              DINT_TO_STRING(max_bad_samples));
        ELSIF NOT ramp_from_noise AND ramp_time = INF_LREAL() THEN
            problem := 'ramp_time must be a number (NaN: the noise phase duration; <= 0: no ramp), not +inf';
        ELSIF ramp_hit_samples < 0 THEN
            problem := CONCAT('ramp_hit_samples must be an int >= 0 (0: the hit on the low-passed signal), got ',
                              DINT_TO_STRING(ramp_hit_samples));
        ELSE
            problem := '';
        END_IF;
        IF problem <> '' THEN
            active := FALSE;
            phase := 'ABORT';
            aborted := TRUE;
            abort_reason := problem;
            remaining_s := nan;
            RETURN;
        END_IF;
        u_op := u0;
        x_lp := x;
        n_ready_l := noise_samples;
        est_fresh := TRUE;
        lp_fresh := TRUE;
        lp_sigma := 1.0;
        relay_fresh := FALSE;
        active := TRUE;
        phase := 'NOISE';
        uc := u_op;
        IF uc > u_max THEN uc := u_max; END_IF;
        IF uc < u_min THEN uc := u_min; END_IF;
        u := uc;
    ELSE
        IF phase = 'IDLE' AND u0 - u0 = 0.0 THEN
            u := u0;
        END_IF;
        RETURN;
    END_IF;
ELSE
    elapsed_s := elapsed_s + dt;
END_IF;

t := elapsed_s;
ok := y - y = 0.0;
IF lp_fresh THEN
    yf := nan;
ELSE
    yf := lp.yf;
END_IF;
stopping := FALSE;
stop_phase := 'ABORT';
IF sensor_fault THEN
    stopping := TRUE;
    stop_reason := 'sensor fault flag set';
ELSIF abort THEN
    stopping := TRUE;
    stop_reason := 'operator abort';
ELSE
    IF ok THEN
        bad_consec := 0;
        IF y < y_min OR y > y_max THEN
            stopping := TRUE;
            stop_reason := CONCAT('y = ', LREAL_TO_STRING(y), ' outside [y_min, y_max] = [',
                                  LREAL_TO_STRING(y_min), ', ', LREAL_TO_STRING(y_max), ']');
        END_IF;
    ELSE
        bad_samples := bad_samples + 1;
        bad_consec := bad_consec + 1;
        IF n_bad < AT_MAX_BAD THEN
            n_bad := n_bad + 1;
            bad_index[n_bad] := rec_n;
        ELSE
            stopping := TRUE;
            stop_reason := CONCAT('more than ', DINT_TO_STRING(AT_MAX_BAD),
                                  ' non-finite samples (AT_MAX_BAD)');
        END_IF;
        IF NOT stopping AND bad_consec > max_bad_samples THEN
            stopping := TRUE;
            stop_reason := CONCAT('y not finite for ', DINT_TO_STRING(bad_consec),
                                  ' consecutive scans (max_bad_samples = ',
                                  DINT_TO_STRING(max_bad_samples), ')');
        END_IF;
    END_IF;
    IF NOT stopping AND t >= timeout THEN
        stopping := TRUE;
        stop_reason := CONCAT('timeout: ', LREAL_TO_STRING(t), ' s >= ',
                              LREAL_TO_STRING(timeout), ' s in phase ', phase, ' after ',
                              DINT_TO_STRING(switches), ' switches');
    END_IF;
END_IF;

IF NOT stopping AND phase = 'NOISE' THEN
    est(y := y, n_ready := n_ready_l, reset := est_fresh, dt := dt);
    est_fresh := FALSE;
    noise_samples_used := est.n;
    sigma_samples := est.n;
    lp(y := y, x := x_lp, sigma := lp_sigma, reset := lp_fresh);
    IF ok THEN
        lp_fresh := FALSE;
    END_IF;
    IF lp_fresh THEN
        yf := nan;
    ELSE
        yf := lp.yf;
    END_IF;
    rec_phase_now := P_NOISE;
    uc := u;
    (* the statistical stop: from noise_min valid samples on, when the drift test is
       clear either way *)
    settled := FALSE;
    IF NOT est.ready AND noise_min > 0 AND est.n >= noise_min AND est.n_e >= 2 THEN
        IF NOT (est.drift_ls = est.drift_ls AND est.drift_se = est.drift_se
                AND est.drift_se > 0.0) THEN
            settled := TRUE;  (* noise free (or no slope yet): nothing more to learn *)
        ELSE
            z := ABS(est.drift_ls) / est.drift_se;
            settled := z <= DRIFT_CLEAR OR z >= DRIFT_KNOWN;
        END_IF;
    END_IF;
    IF est.ready OR settled THEN
        phase := 'RELAY';
        relay_fresh := TRUE;
    END_IF;
    (* record below *)
ELSIF NOT stopping AND phase = 'RELAY' THEN
    fresh := relay_fresh;
    dt_rel := dt;
    IF fresh THEN
        (* enter the relay: reference, drift, hysteresis, ramp *)
        sigma := est.sigma;
        a := est.drift_ls;
        IF a <> a THEN
            a := 0.0;
        END_IF;
        drift_raw := a;
        se := est.drift_se;
        IF se = se AND ABS(a) <= DRIFT_SIGNIFICANCE * se THEN
            a := 0.0;
        END_IF;
        IF est.t_mean = est.t_mean THEN
            t_mid := est.t_mean;
        ELSE
            t_mid := t;
        END_IF;
        y0 := est.mean + a * (t - t_mid);
        drift_diff := est.drift;
        scale := MAX(ABS(y0), 1.0);
        noise_free := NOT (sigma = sigma AND sigma > NOISE_FREE_REL * scale);
        IF noise_free THEN
            eps := NOISE_FREE_HYST * scale;
        ELSE
            eps := hysteresis_factor * sigma;
        END_IF;
        IF min_hysteresis = min_hysteresis AND min_hysteresis > eps THEN
            eps := min_hysteresis;
        END_IF;
        IF ramp_from_noise OR ramp_time <> ramp_time THEN
            (* the duration of a full-length noise phase (noise_samples scans) *)
            tr := t * DINT_TO_LREAL(noise_samples) / DINT_TO_LREAL(MAX(rec_n, 1));
        ELSE
            tr := ramp_time;
        END_IF;
        t_relay := t;
        drift := a;
        noise_sigma := sigma;
        hysteresis := eps;
        ramp_used := tr;
        r_amp := relay_amplitude;
        r_gamma := gamma;
        r_dir := direction;
        r_ramp_start := ramp_start;
        r_hit_samples := ramp_hit_samples;
        IF noise_free THEN
            lp_sigma := 0.0;
        ELSE
            lp_sigma := 1.0;
        END_IF;
        lp(y := 0.0, x := x_lp, sigma := lp_sigma, reset := TRUE);
        lp_fresh := FALSE;
        relay_fresh := FALSE;
        dt_rel := 0.0;
        pred_end := nan;
        (* announce: relay start *)
        end_s := nan;
        IF relauto THEN
            tl := auto_time_limit;
            IF tl = tl AND tl < INF_LREAL() AND tl <> NO_LIMIT THEN
                end_s := tl;
            END_IF;
        END_IF;
        expected_end_s := end_s;
        IF n_pred < AT_MAX_PRED THEN
            n_pred := n_pred + 1;
            pred_event[n_pred] := 0;
            pred_at_s[n_pred] := t;
            pred_end_s[n_pred] := end_s;
        END_IF;
    ELSIF relay.switches = 0 AND est.n < noise_samples THEN
        (* after a statistical stop of the noise phase: sigma_eta (only sigma_eta) goes on
           learning from the one-step difference until switch 1 or noise_samples valid
           samples in all, and eps follows it *)
        est(y := y, n_ready := n_ready_l, reset := FALSE, dt := dt);
        sigma_samples := est.n;
        IF NOT noise_free AND est.sigma = est.sigma AND est.sigma > 0.0 THEN
            eps := hysteresis_factor * est.sigma;
            IF min_hysteresis = min_hysteresis AND min_hysteresis > eps THEN
                eps := min_hysteresis;
            END_IF;
            noise_sigma := est.sigma;
            hysteresis := eps;
        END_IF;
    END_IF;
    trel := t - t_relay;
    ref := y0 + drift * trel;
    IF ok THEN
        y_lp := y - ref;
    ELSE
        y_lp := nan;
    END_IF;
    lp(y := y_lp, x := x_lp, sigma := lp_sigma, reset := FALSE);
    yf := ref + lp.yf;
    n_before := relay.switches;
    IF fresh THEN
        drive_first := 0.0;
    ELSIF n_before = 0 THEN  (* the first level's drive, as applied over the last interval *)
        drive_first := drive_first + ABS(u - u_op) * dt_rel;
    END_IF;
    IF ok THEN
        y_lp := yf;
        y_raw_now := y;
    ELSE
        y_lp := nan;
        y_raw_now := nan;
    END_IF;
    relay(y := y_lp, y_raw := y_raw_now, hit_samples := r_hit_samples, y0 := y0, drift := drift, hysteresis := hysteresis, u0 := u_op,
          amplitude := r_amp, gamma := r_gamma, direction := r_dir,
          n_switches := n_sw + n_end, ramp_time := ramp_used, ramp_start := r_ramp_start,
          start_level := lvl0, reset := fresh, dt := dt_rel);
    relay_high := relay.relay_high;
    relay_low := relay.relay_low;
    relay_amp_eff := relay.amp_eff;
    rec_phase_now := P_RELAY;
    uc := relay.u;
    switched := relay.switches <> n_before;
    first := FALSE;
    announce := FALSE;
    IF relauto THEN
        (* RelAuto: every crossing from the second on completes a RelK record *)
        tl := auto_time_limit;
        IF switched THEN
            nsw := relay.switches;
            IF nsw = 1 THEN
                (* t1_drive: the drive up to switch 1 as the time of a step to the final
                   amplitude of the first level (= t1 without a ramp) *)
                IF lvl0 > 0 THEN
                    full := relay.amp_eff;
                ELSE
                    full := relay.amp_eff * r_gamma;
                END_IF;
                IF full > 0.0 THEN
                    t1_drive := drive_first / full;
                ELSE
                    t1_drive := nan;
                END_IF;
                t_ramp_hit := relay.t_hit;
            END_IF;
            IF nsw <= AT_MAX_TIMES THEN
                sw_times[nsw] := t;
            END_IF;
            t_period := relay.t_period;
            switches := nsw;
            IF nsw >= 2 THEN
                checkpoint := nsw - 1;
                n_sw_times := nsw - 1;
                t_end_crossing := t;
            END_IF;
            reason := '';
            IF nsw > n_sw THEN
                reason := CONCAT('auto_max_switches = ', DINT_TO_STRING(n_sw));
            ELSIF nsw >= 2 AND tl = tl AND t >= tl THEN
                reason := CONCAT('time limit ', LREAL_TO_STRING(tl), ' s');
            END_IF;
            IF reason <> '' THEN
                switches := nsw - 1;
                auto_stop := reason;
                stopping := TRUE;
                stop_phase := 'DONE';
                stop_reason := '';
            ELSE
                announce := TRUE;
            END_IF;
        END_IF;
        IF NOT stopping AND certain AND checkpoint >= 1 THEN
            auto_stop := CONCAT('certain at checkpoint ', DINT_TO_STRING(checkpoint));
            stopping := TRUE;
            stop_phase := 'DONE';
            stop_reason := '';
        END_IF;
        IF NOT stopping AND tl = tl AND tl <> NO_LIMIT THEN
            remaining_s := MAX(tl - t, 0.0);
        END_IF;
    ELSIF switched THEN
        (* crossing N+1 ends the relay phase: not a switch, but its interval counts *)
        switches := MIN(relay.switches, n_sw);
        t_period := relay.t_period;
        nsw := relay.switches;
        IF nsw = 1 THEN
            (* t1_drive: the drive up to switch 1 as the time of a step to the final
               amplitude of the first level (= t1 without a ramp) *)
            IF lvl0 > 0 THEN
                full := relay.amp_eff;
            ELSE
                full := relay.amp_eff * r_gamma;
            END_IF;
            IF full > 0.0 THEN
                t1_drive := drive_first / full;
            ELSE
                t1_drive := nan;
            END_IF;
            t_ramp_hit := relay.t_hit;
        END_IF;
        IF relay.switches <= n_sw THEN
            n_sw_times := n_sw_times + 1;
            sw_times[n_sw_times] := t;
        ELSE
            t_end_crossing := t;
        END_IF;
        IF relay.done THEN
            IF ch_len > 0.0 THEN
                (* enter the chirp *)
                amp := chirp_amplitude;
                IF NOT (amp - amp = 0.0 AND amp > 0.0) THEN
                    amp := relay.amp_eff;
                END_IF;
                IF relay.level > 0 THEN
                    ch_sign := 1.0;
                ELSE
                    ch_sign := -1.0;
                END_IF;
                chirp_amp := amp;
                chirp(u0 := u_op, amplitude := amp, t_period := relay.t_period,
                      chirp_length := ch_len, sign := ch_sign, reset := TRUE, dt := 0.0);
                t_chirp := t;
                phase := 'CHIRP';
                chirp_duration := chirp.duration;
                chirp_f_end := chirp.f_end;
                IF chirp.done THEN  (* invalid T_period: nothing to sweep *)
                    stopping := TRUE;
                    stop_phase := 'DONE';
                    stop_reason := '';
                ELSE
                    remaining_s := chirp.duration;
                    rec_phase_now := P_CHIRP;
                    uc := chirp.u;
                END_IF;
            ELSE
                stopping := TRUE;
                stop_phase := 'DONE';
                stop_reason := '';
            END_IF;
        ELSE
            first := TRUE;  (* predict, then announce *)
            announce := TRUE;
        END_IF;
    ELSIF switches >= 1 AND trel > pred_next THEN
        first := TRUE;
    END_IF;
    IF NOT stopping AND phase = 'RELAY' AND first THEN
        (* predicted next switch and end (relay time) from the observed level durations *)
        c := relay.switches;
        IF c >= 1 THEN
            d_low := nan;
            d_high := nan;
            IF c = 1 THEN  (* only the first switch: the low level as a fraction of its time *)
                d := relay.switch_times[1];
                IF t1_drive = t1_drive THEN  (* the ramp's drive deficit is not process time *)
                    d := d - SW1_RAMP_SHARE * (d - t1_drive);
                END_IF;
                d_low := SW1_LOW_FACTOR * d;
                IF lvl0 > 0 THEN  (* high first: the period after switch 1 is held across gamma *)
                    d_low := d_low * ((1.0 + SW1_GAMMA_REF) / (1.0 + r_gamma));
                END_IF;
            END_IF;
            FOR k := 1 TO c - 1 DO  (* interval after switch k, at level lvl0*(-1)^k *)
                IF (k MOD 2 = 1) = (lvl0 > 0) THEN
                    d_low := relay.switch_times[k + 1] - relay.switch_times[k];
                ELSE
                    d_high := relay.switch_times[k + 1] - relay.switch_times[k];
                END_IF;
            END_FOR;
            tp := relay.t_period;
            t_last := relay.switch_times[c];
            first := TRUE;
            FOR k := c TO n_sw + n_end - 1 DO
                IF (k MOD 2 = 1) = (lvl0 > 0) THEN
                    d := d_low;
                ELSE
                    d := d_high;
                END_IF;
                IF d <> d THEN  (* a level not observed yet: area balance, high = gamma*low *)
                    IF d_low = d_low THEN
                        d := r_gamma * d_low;
                    ELSE
                        d := d_high / r_gamma;
                    END_IF;
                END_IF;
                t_next := t_last + d;
                IF first THEN
                    t_next := MAX(t_next, trel);
                    pred_next := t_next;
                    first := FALSE;
                END_IF;
                gap := t_next - t_last;
                IF tp <> tp OR gap > tp THEN
                    tp := gap;
                END_IF;
                t_last := t_next;
            END_FOR;
            IF first THEN
                pred_next := INF_LREAL();
            END_IF;
            pred_end := t_last + ch_len * tp;
        END_IF;
    END_IF;
    IF announce THEN
        (* publish the expected end (experiment time) and keep it for the report *)
        IF pred_end = pred_end THEN
            end_s := t_relay + pred_end;
        ELSE
            end_s := nan;
        END_IF;
        IF relauto THEN
            tl := auto_time_limit;
            IF tl = tl AND tl < INF_LREAL() AND tl <> NO_LIMIT THEN
                end_s := tl;
            ELSE
                end_s := nan;
            END_IF;
        END_IF;
        expected_end_s := end_s;
        IF n_pred < AT_MAX_PRED THEN
            n_pred := n_pred + 1;
            pred_event[n_pred] := switches;
            pred_at_s[n_pred] := t;
            pred_end_s[n_pred] := end_s;
        END_IF;
    END_IF;
    IF NOT stopping AND phase = 'RELAY' AND switches >= 1 AND pred_end = pred_end THEN
        remaining_s := MAX(pred_end - trel, 0.0);
    END_IF;
ELSIF NOT stopping AND phase = 'CHIRP' THEN
    ref := y0 + drift * (t - t_relay);
    lp(y := y - ref, x := x_lp, sigma := lp_sigma, reset := FALSE);
    yf := ref + lp.yf;
    chirp(u0 := u_op, amplitude := chirp_amp, t_period := t_period, chirp_length := ch_len,
          sign := ch_sign, reset := FALSE, dt := dt);
    IF chirp.done THEN
        stopping := TRUE;
        stop_phase := 'DONE';
        stop_reason := '';
    ELSE
        remaining_s := MAX(chirp.duration - chirp.t, 0.0);
        rec_phase_now := P_CHIRP;
        uc := chirp.u;
    END_IF;
END_IF;

IF NOT stopping THEN
    (* clamp and record this scan's sample *)
    IF uc > u_max THEN uc := u_max; END_IF;
    IF uc < u_min THEN uc := u_min; END_IF;
    u := uc;
    IF rec_n < AT_CAPACITY THEN
        rec_n := rec_n + 1;
        rec_t[rec_n] := t;
        rec_u[rec_n] := uc;
        rec_y[rec_n] := y;
        rec_yf[rec_n] := yf;
        rec_phase[rec_n] := rec_phase_now;
    ELSE
        stopping := TRUE;
        stop_reason := CONCAT('experiment record full (AT_CAPACITY = ',
                              DINT_TO_STRING(AT_CAPACITY), ' samples)');
    END_IF;
END_IF;

IF stopping THEN
    (* end the experiment in this scan: record its sample, release the output *)
    IF rec_n < AT_CAPACITY THEN
        IF phase = 'NOISE' THEN
            rec_phase_now := P_NOISE;
        ELSIF phase = 'RELAY' THEN
            rec_phase_now := P_RELAY;
        ELSE
            rec_phase_now := P_CHIRP;
        END_IF;
        rec_n := rec_n + 1;
        rec_t[rec_n] := t;
        rec_u[rec_n] := u;
        rec_y[rec_n] := y;
        rec_yf[rec_n] := yf;
        rec_phase[rec_n] := rec_phase_now;
    END_IF;
    active := FALSE;
    phase := stop_phase;
    done := stop_phase = 'DONE';
    aborted := stop_phase = 'ABORT';
    abort_reason := stop_reason;
    IF done THEN
        remaining_s := 0.0;
    ELSE
        remaining_s := nan;
    END_IF;
END_IF;
END_FUNCTION_BLOCK
