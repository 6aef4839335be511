(* case: LEN, LEFT, RIGHT, MID, CONCAT, FIND
   expect: n = 11, l = 'hello', r = 'world', m = 'llo w', c = 'ab-cd', f = 7 *)
PROGRAM Main
VAR_OUTPUT n : DINT; l : STRING; r : STRING; m : STRING; c : STRING; f : DINT; END_VAR
VAR s : STRING := 'hello world'; END_VAR
n := LEN(s); l := LEFT(s, 5); r := RIGHT(s, 5); m := MID(s, 5, 3);
c := CONCAT('ab', '-', 'cd'); f := FIND(s, 'world');
END_PROGRAM
