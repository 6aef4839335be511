(* case: names beginning with _
   expect: _y = 3 *)
PROGRAM Main
VAR_OUTPUT _y : INT; END_VAR
VAR _x : INT := 2; END_VAR
_y := _x + 1;
END_PROGRAM
