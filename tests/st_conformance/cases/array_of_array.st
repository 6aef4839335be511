(* case: ARRAY OF ARRAY, multi-dimensional arrays with initial values
   expect: x = 6, y = 5, z = 4 *)
PROGRAM Main
VAR_OUTPUT x : INT; y : INT; z : INT; END_VAR
VAR aa : ARRAY[0..1] OF ARRAY[0..2] OF INT; m : ARRAY[1..2, 1..3] OF INT := [1, 2, 3, 4, 5, 6]; END_VAR
aa[1][2] := 6;
x := aa[1][2]; y := m[2, 2]; z := m[2, 1];
END_PROGRAM
