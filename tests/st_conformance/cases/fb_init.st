(* case: FB instance initialisers
   scans: 3
   expect: q = TRUE, et = T#200MS, k = 4.0 *)
FUNCTION_BLOCK Gain
VAR_INPUT k : LREAL := 1.0; x : LREAL; END_VAR
VAR_OUTPUT y : LREAL; END_VAR
y := k * x;
END_FUNCTION_BLOCK
PROGRAM Main
VAR_OUTPUT q : BOOL; et : TIME; k : LREAL; END_VAR
VAR tmr : TON := (PT := T#200MS); g : Gain := (k := 4.0); END_VAR
tmr(IN := TRUE);
q := tmr.Q; et := tmr.ET;
g(x := 1.0); k := g.y;
END_PROGRAM
