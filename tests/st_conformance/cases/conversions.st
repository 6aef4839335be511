(* case: the *_TO_* conversions (reals round half away from zero, integers wrap)
   expect: a = 3, b = -3, c = 44, d = 2.0, e = '42', f = TRUE, g = 1500, h = T#2S, k = 1500000000 *)
PROGRAM Main
VAR_OUTPUT a : INT; b : INT; c : SINT; d : LREAL; e : STRING; f : BOOL; g : DINT; h : TIME; k : LTIME; END_VAR
a := REAL_TO_INT(2.5); b := LREAL_TO_INT(-2.5); c := INT_TO_SINT(300); d := INT_TO_LREAL(2);
e := INT_TO_STRING(42); f := INT_TO_BOOL(5); g := TIME_TO_DINT(T#1.5S); h := DINT_TO_TIME(2000);
k := TIME_TO_LTIME(T#1.5S);
END_PROGRAM
