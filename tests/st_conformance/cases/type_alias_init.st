(* case: an initial value in a TYPE declaration
   refuse: an initial value in a type declaration is not supported by the softplc ST compiler *)
TYPE T_Level : LREAL := 1.5; END_TYPE
PROGRAM Main
VAR x : T_Level; END_VAR
END_PROGRAM
