(* case: THIS^ (members and methods of the block itself)
   expect: v = 3, w = 6 *)
FUNCTION_BLOCK Box
VAR_OUTPUT v : INT; w : INT; END_VAR
VAR hidden : INT := 2; END_VAR
THIS^.v := THIS^.hidden + 1;
w := THIS^.Twice();
END_FUNCTION_BLOCK
METHOD Twice : INT
Twice := v * 2;
END_METHOD
PROGRAM Main
VAR_OUTPUT v : INT; w : INT; END_VAR
VAR b : Box; END_VAR
b(); v := b.v; w := b.w;
END_PROGRAM
