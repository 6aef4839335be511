(* case: R_TRIG, F_TRIG, TON, TOF, TP, CTU, CTD, CTUD
   scans: 4
   expect: rt = 0, ft = 0, ton_q = TRUE, tof_q = TRUE, tp_q = FALSE, ctu_cv = 4, ctd_cv = 7, ctud_cv = 4 *)
PROGRAM Main
VAR_OUTPUT rt : INT; ft : INT; ton_q : BOOL; tof_q : BOOL; tp_q : BOOL; ctu_cv : INT; ctd_cv : INT; ctud_cv : INT; END_VAR
VAR r : R_TRIG; f : F_TRIG; t1 : TON; t2 : TOF; t3 : TP; c1 : CTU; c2 : CTD; c3 : CTUD; n : INT; tick : BOOL; END_VAR
n := n + 1; tick := NOT tick;
r(CLK := TRUE); IF r.Q THEN rt := rt + 1; END_IF
IF n = 1 THEN rt := 0; END_IF
f(CLK := FALSE); IF f.Q THEN ft := ft + 1; END_IF
t1(IN := TRUE, PT := T#300MS); ton_q := t1.Q;
t2(IN := FALSE, PT := T#1S); tof_q := NOT t2.Q;
t3(IN := n = 1, PT := T#200MS); tp_q := t3.Q;
c1(CU := tick, PV := 10); IF n = 4 THEN ctu_cv := c1.CV * 2; END_IF
c2(CD := tick, LD := n = 1, PV := 8); ctd_cv := c2.CV;
c3(CU := tick, CD := FALSE, R := FALSE, LD := FALSE, PV := 5, CV => ctud_cv); ctud_cv := ctud_cv * 2;
END_PROGRAM
