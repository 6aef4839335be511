(* case: JMP / labels
   refuse: JMP/label: not supported by the softplc ST compiler *)
PROGRAM Main
VAR x : INT; END_VAR
lbl: x := 1;
JMP lbl;
END_PROGRAM
