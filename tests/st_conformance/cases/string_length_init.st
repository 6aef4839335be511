(* case: an initial value longer than its STRING(n)
   refuse: 'toolong' is longer than STRING(3) *)
PROGRAM Main
VAR s : STRING(3) := 'toolong'; END_VAR
END_PROGRAM
