(* case: SEL, LIMIT, MUX, MAX, MIN
   expect: s = 20, l = 10, m = 30, mx = 7.5, mn = -2, tmax = T#2S *)
PROGRAM Main
VAR_OUTPUT s : INT; l : INT; m : INT; mx : LREAL; mn : INT; tmax : TIME; END_VAR
s := SEL(TRUE, 10, 20); l := LIMIT(0, 15, 10); m := MUX(2, 10, 20, 30);
mx := MAX(1.0, 7.5, 3); mn := MIN(4, -2, 9); tmax := MAX(T#1S, T#2S);
END_PROGRAM
