(* case: POINTER TO
   refuse: pointers and references are not supported by the softplc ST compiler *)
PROGRAM Main
VAR p : POINTER TO INT; END_VAR
END_PROGRAM
