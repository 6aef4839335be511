(* case: SHL, SHR, ROL, ROR on bit strings
   expect: a = 240, b = 15, c = 30, d = 135 *)
PROGRAM Main
VAR_OUTPUT a : BYTE; b : BYTE; c : BYTE; d : BYTE; END_VAR
a := SHL(BYTE#16#FF, 4); b := SHR(BYTE#16#F0, 4); c := ROL(BYTE#16#0F, 1); d := ROR(BYTE#16#0F, 1);
END_PROGRAM
