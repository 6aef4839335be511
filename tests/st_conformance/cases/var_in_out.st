(* case: VAR_IN_OUT (FUNCTION_BLOCK and FUNCTION)
   scans: 2
   expect: n = 4, total = 6, arr0 = 4 *)
FUNCTION_BLOCK Inc
VAR_IN_OUT v : DINT; a : ARRAY[0..1] OF INT; END_VAR
v := v + 1; a[0] := a[0] + 1;
END_FUNCTION_BLOCK
FUNCTION AddTo : BOOL
VAR_INPUT x : DINT; END_VAR
VAR_IN_OUT acc : DINT; END_VAR
acc := acc + x; AddTo := TRUE;
END_FUNCTION
PROGRAM Main
VAR_OUTPUT n : DINT; total : DINT; arr0 : INT; END_VAR
VAR inc : Inc; arr : ARRAY[0..1] OF INT; ok : BOOL; END_VAR
inc(v := n, a := arr); inc(v := n, a := arr);
ok := AddTo(3, acc := total);
arr0 := arr[0];
END_PROGRAM
