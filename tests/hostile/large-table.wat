;; One table of 100,000,000 funcref elements (1.6 GB of slots): refused by the store-wide bound (memory).
(component
  (core module $m
    (memory (export "mem") 1)
    (table 100000000 funcref)
    (global $bump (mut i32) (i32.const 4096))
    (func (export "realloc") (param i32 i32 i32 i32) (result i32)
      (local $p i32)
      global.get $bump
      local.set $p
      global.get $bump
      local.get 3
      i32.add
      global.set $bump
      local.get $p)
    ;; describe: a record of two strings at offset 64 -> ("hostile", "0.1.0")
    (data (memory 0) (i32.const 0) "hostile0.1.0")
    (data (memory 0) (i32.const 64) "\00\00\00\00\07\00\00\00\07\00\00\00\05\00\00\00")
    (func (export "describe") (result i32) i32.const 64)
    ;; run: ok("{}") -- a result<string,string> at offset 128: tag 0, ptr 96, len 2
    (data (memory 0) (i32.const 96) "{}")
    (data (memory 0) (i32.const 128) "\00\00\00\00\60\00\00\00\02\00\00\00")
    (func (export "run") (param i32 i32) (result i32) i32.const 128)
  )
  (core instance $i0 (instantiate $m))
  (type $info (record (field "name" string) (field "version" string)))
  (export $info_e "skill-info" (type $info))
  (func $describe (result $info_e) (canon lift (core func $i0 "describe") (memory (core memory $i0 "mem")) (realloc (core func $i0 "realloc"))))
  (func $run (param "input-json" string) (result (result string (error string))) (canon lift (core func $i0 "run") (memory (core memory $i0 "mem")) (realloc (core func $i0 "realloc"))))
  (export "describe" (func $describe))
  (export "run" (func $run))
)
