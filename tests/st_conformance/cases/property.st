(* case: PROPERTY
   refuse: PROPERTY, INTERFACE and IMPLEMENTS are not supported by the softplc ST compiler *)
FUNCTION_BLOCK Box
VAR v : INT; END_VAR
END_FUNCTION_BLOCK
PROPERTY Value : INT
END_PROPERTY
