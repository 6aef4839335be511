(* case: FUNCTION with VAR_OUTPUT and an input's default value
   expect: q = 7, r = 2, ok = TRUE, s = 15 *)
FUNCTION DivMod : BOOL
VAR_INPUT a : DINT; b : DINT := 3; END_VAR
VAR_OUTPUT quot : DINT; rem : DINT; END_VAR
quot := a / b; rem := a MOD b; DivMod := TRUE;
END_FUNCTION
FUNCTION Scale : DINT
VAR_INPUT x : DINT; k : DINT := 5; END_VAR
Scale := x * k;
END_FUNCTION
PROGRAM Main
VAR_OUTPUT q : DINT; r : DINT; ok : BOOL; s : DINT; END_VAR
ok := DivMod(a := 23, quot => q, rem => r);
s := Scale(3);
END_PROGRAM
