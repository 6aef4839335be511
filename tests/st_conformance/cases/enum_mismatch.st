(* case: an integer assigned to an ENUM variable
   refuse: cannot assign ANY_INT to E_M *)
TYPE E_M : (A, B); END_TYPE
PROGRAM Main
VAR m : E_M; END_VAR
m := 1;
END_PROGRAM
