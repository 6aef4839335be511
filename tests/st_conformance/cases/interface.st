(* case: INTERFACE
   refuse: PROPERTY, INTERFACE and IMPLEMENTS are not supported by the softplc ST compiler *)
INTERFACE I_Run
END_INTERFACE
