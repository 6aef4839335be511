(* case: an initial value outside the variable's type
   refuse: 300 is outside BYTE (0..255) *)
PROGRAM Main
VAR_OUTPUT b : BYTE := 300; END_VAR
END_PROGRAM
