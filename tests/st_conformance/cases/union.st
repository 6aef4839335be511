(* case: UNION
   refuse: unions (several types over one memory) are not supported *)
TYPE U : UNION i : INT; b : ARRAY[0..1] OF BYTE; END_UNION END_TYPE
