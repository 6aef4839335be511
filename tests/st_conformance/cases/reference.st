(* case: REFERENCE TO
   refuse: pointers and references are not supported by the softplc ST compiler *)
PROGRAM Main
VAR r : REFERENCE TO INT; END_VAR
END_PROGRAM
