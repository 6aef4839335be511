(* case: CASE with VAR CONSTANT labels, ranges and lists
   expect: a = 1, b = 2, c = 3, d = 9 *)
PROGRAM Main
VAR_OUTPUT a : INT; b : INT; c : INT; d : INT; END_VAR
VAR CONSTANT MODE_A : INT := 1; MODE_B : INT := 7; END_VAR
VAR k : INT; END_VAR
FOR k := 1 TO 4 DO
  CASE k OF
    MODE_A: a := 1;
    2, 3: b := 2;
    4..MODE_B: c := 3;
  ELSE d := 9;
  END_CASE
END_FOR
CASE 100 OF 1: d := 0; ELSE d := 9; END_CASE
END_PROGRAM
