(* case: THIS / SUPER
   refuse: object-oriented ST (METHOD, PROPERTY, THIS, SUPER) is not supported *)
FUNCTION_BLOCK Box
VAR v : INT; END_VAR
THIS^.v := 1;
END_FUNCTION_BLOCK
