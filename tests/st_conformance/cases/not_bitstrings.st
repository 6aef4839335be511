(* case: NOT on BYTE / WORD / DWORD is unsigned
   expect: b = 240, w = 65280, d = 4294967295, i = 240, s = -16 *)
PROGRAM Main
VAR_OUTPUT b : BYTE; w : WORD; d : DWORD; i : INT; s : SINT; END_VAR
b := NOT BYTE#16#0F; w := NOT WORD#16#00FF; d := NOT DWORD#0; i := BYTE_TO_INT(NOT BYTE#16#0F);
s := NOT SINT#15;
END_PROGRAM
