(* case: pragmas and attributes are ignored with a note
   expect: y = 2 *)
{attribute 'qualified_only'}
TYPE E_M : (A, B); END_TYPE
{attribute 'hide_all_locals'}
PROGRAM Main
VAR_OUTPUT
    {attribute 'OPC.UA.DA' := '1'}
    y : INT;
END_VAR
y := 2;
END_PROGRAM
