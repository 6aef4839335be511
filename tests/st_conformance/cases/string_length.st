(* case: STRING(n) keeps at most n characters
   expect: s = 'hello', t = 'abc', u = 'hello world' *)
PROGRAM Main
VAR_OUTPUT s : STRING(5); t : STRING[10] := 'abc'; u : STRING; END_VAR
s := CONCAT('hello', ' world'); u := CONCAT('hello', ' world');
END_PROGRAM
