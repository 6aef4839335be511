(* case: an ENUM type's default value
   expect: m = 1 *)
TYPE E_Mode : (Off, Auto, Manual) := Auto; END_TYPE
PROGRAM Main
VAR_OUTPUT m : INT; END_VAR
VAR mode : E_Mode; END_VAR
m := TO_INT(mode);
END_PROGRAM
