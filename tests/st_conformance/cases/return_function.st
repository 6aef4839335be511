(* case: FUNCTION, RETURN, recursion
   expect: f = 120, r = 1, p = 1 *)
FUNCTION Fact : DINT
VAR_INPUT n : DINT; END_VAR
IF n <= 1 THEN Fact := 1; RETURN; END_IF
Fact := n * Fact(n - 1);
END_FUNCTION
FUNCTION_BLOCK Early
VAR_OUTPUT r : INT; END_VAR
r := 1; RETURN; r := 2;
END_FUNCTION_BLOCK
PROGRAM Main
VAR_OUTPUT f : DINT; r : INT; p : INT; END_VAR
VAR e : Early; END_VAR
f := Fact(5); e(); r := e.r; p := 1;
END_PROGRAM
