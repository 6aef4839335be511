(* case: STRUCT member initial values
   expect: k = 1.5, n = 3, a1 = 20, inner_x = 7, p2k = 2.5, p2n = 3 *)
TYPE Inner : STRUCT x : INT := 7; END_STRUCT END_TYPE
TYPE Params : STRUCT
    k : LREAL := 1.5;
    n : DINT := 3;
    a : ARRAY[0..2] OF INT := [10, 20, 30];
    inner : Inner;
END_STRUCT END_TYPE
PROGRAM Main
VAR_OUTPUT k : LREAL; n : DINT; a1 : INT; inner_x : INT; p2k : LREAL; p2n : DINT; END_VAR
VAR p : Params; p2 : Params := (k := 2.5); END_VAR
k := p.k; n := p.n; a1 := p.a[1]; inner_x := p.inner.x; p2k := p2.k; p2n := p2.n;
END_PROGRAM
