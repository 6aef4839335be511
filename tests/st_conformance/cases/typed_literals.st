(* case: typed literals (INT#5, BYTE#16#FF, REAL#1.5, 2#1010)
   expect: i = 5, b = 255, r = 1.5, bits = 10, w = 4660 *)
PROGRAM Main
VAR_OUTPUT i : INT; b : BYTE; r : REAL; bits : BYTE; w : WORD; END_VAR
i := INT#5; b := BYTE#16#FF; r := REAL#1.5; bits := 2#1010; w := WORD#16#1234;
END_PROGRAM
