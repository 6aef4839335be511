(* case: type aliases (TYPE T : LREAL; TYPE A : ARRAY ... OF ...)
   expect: x = 2.5, a2 = 7 *)
TYPE T_Level : LREAL; END_TYPE
TYPE T_Buf : ARRAY[1..3] OF INT; END_TYPE
PROGRAM Main
VAR_OUTPUT x : T_Level; a2 : INT; END_VAR
VAR b : T_Buf; END_VAR
x := 2.5; b[2] := 7; a2 := b[2];
END_PROGRAM
