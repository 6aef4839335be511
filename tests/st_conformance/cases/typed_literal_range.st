(* case: a typed literal outside its type
   refuse: BYTE#300 is outside BYTE (0..255) *)
PROGRAM Main
VAR_OUTPUT b : BYTE; END_VAR
b := BYTE#300;
END_PROGRAM
