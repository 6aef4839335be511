(* case: VAR_GLOBAL
   refuse: global variables are not supported by the softplc ST compiler *)
VAR_GLOBAL g : INT; END_VAR
